"""The render agents at the DF, followed by fipa-subscribe (agents/render_directory.py), on both
XMPP servers, and the pure replay of notifications on a search."""

from __future__ import annotations

import asyncio
import time

import pytest
from event_helpers import Traffic, until

from magarro.agents.render_directory import RenderDirectory, apply_notification, rebase
from magarro.ontology.agent_management import (
    AGENT_MANAGEMENT, DfAgentDescription, DfNotification, Deregister, Modify, NotificationEvent,
    Property, Register, ServiceDescription,
)
from magarro.platform.agent import FipaAgent
from magarro.platform.df import DfAgent

AM = AGENT_MANAGEMENT.name


def _entry(name: str, *tags: str) -> DfAgentDescription:
    props = (Property(name="variant", value="llvm_ad_rgb"), Property(name="cores", value="2"),
             Property(name="memory-gib", value="4.0"),
             *(Property(name="tag", value=t) for t in tags))
    return DfAgentDescription(name=name, services=(ServiceDescription(type="render",
                                                                      properties=props),))


def _note(event: str, entry: DfAgentDescription) -> DfNotification:
    return DfNotification(event=NotificationEvent(event), description=entry)


def test_rebase__registered_during_the_search__kept_whichever_side_it_fell():
    # base computed before a registered, answered after it: the window's note is replayed
    a, b = _entry("a@h"), _entry("b@h")
    assert set(rebase((a,), [_note("registered", b)])) == {"a@h", "b@h"}
    # the base already holds it (computed after): replaying changes nothing
    assert set(rebase((a, b), [_note("registered", b)])) == {"a@h", "b@h"}
    # left during the search, whichever side: gone
    assert set(rebase((a, b), [_note("deregistered", b)])) == {"a@h"}
    assert set(rebase((a,), [_note("registered", b), _note("deregistered", b)])) == {"a@h"}


def test_apply_notification__modified__capabilities_replaced_input_unchanged():
    before = {"a@h": _entry("a@h")}
    after = apply_notification(before, _note("modified", _entry("a@h", "gpu")))
    assert after["a@h"].services[0].properties[-1].value == "gpu"
    assert before["a@h"] == _entry("a@h")


async def test_render_directory__agents_come_change_and_go__seen_within_0_2_s_no_search(started):
    # observer: directory on the DF (subscribe, one base search); a registers -> seen;
    # a modifies (tag gpu) -> capabilities change; a deregisters -> gone; each within 0.2 s (or
    # the request's round trip, if longer) of the DF's answer, and no message between observer and DF meanwhile but the notifications
    df = await started(DfAgent, "df")
    observer = await started(FipaAgent, "observer")
    agent = await started(FipaAgent, "render")
    traffic = Traffic(observer, df.address)
    directory = RenderDirectory(observer, df.address)
    directory.start()
    try:
        await until(lambda: directory.live, 5, "the subscription open and the base searched")
        assert await directory.render_agents() == {}
        quiet_from = time.monotonic()
        caps = directory.capabilities
        for action, check in (
                (Register(description=_entry(agent.address)), lambda: agent.address in caps()),
                (Modify(description=_entry(agent.address, "gpu")),
                 lambda: caps()[agent.address].tags == ("gpu",)),
                (Deregister(description=_entry(agent.address)),
                 lambda: agent.address not in caps())):
            change = directory.changed()
            sent = time.monotonic()
            assert (await agent.request(df.address, action, ontology=AM, timeout=10)).ok
            answered = time.monotonic()
            await asyncio.wait_for(asyncio.shield(change), 2)
            # pushed as the DF answers: no later than the request's own round trip after its
            # answer (0.2 s at least; the round trip measured here grows with the load)
            assert check() and time.monotonic() - answered < max(0.2, answered - sent)
        exchanged = traffic.since(quiet_from)
        assert [p for _, way, p in exchanged] == ["inform"] * 3   # notifications, no search
        assert all(way == "received" for _, way, _ in exchanged)
    finally:
        await directory.close()
    await until(lambda: not df.subscriptions, 3, "the DF forgot the closed subscription")


async def test_render_directory__df_refuses__searches_instead(started):
    # a DF that admits nobody refuses the subscription: render_agents() still answers (a search,
    # also refused: {}), and the directory is not live
    class Nobody:
        def admitted(self, jid: str) -> bool:
            return False

    df = await started(DfAgent, "df-closed", admission=Nobody())
    observer = await started(FipaAgent, "outsider")
    directory = RenderDirectory(observer, df.address)
    directory.start()
    try:
        change = directory.changed()
        await asyncio.wait_for(asyncio.shield(change), 5)   # the failed attempt is a change
        assert not directory.live and await directory.render_agents() == {}
    finally:
        await directory.close()


@pytest.mark.prosody
@pytest.mark.parametrize("xmpp", ["prosody"], indirect=True)   # pyjabber sends no presence
async def test_df__subscribers_session_ends__its_subscription_ends(started):
    # Prosody sends the DF the subscriber's unavailable presence (it sent directed presence):
    # the DF drops the subscription at once instead of notifying nobody for ever
    df = await started(DfAgent, "df-leave")
    observer = await started(FipaAgent, "leaving")
    directory = RenderDirectory(observer, df.address)
    directory.start()
    await until(lambda: directory.live, 5, "subscribed")
    assert len(df.subscriptions) == 1
    directory._task.cancel()          # no cancel sent: the session just ends
    await observer.stop()
    await until(lambda: not df.subscriptions, 5, "the DF dropped the subscription")
