"""AMS and DF conformance over real XMPP between OS processes, on pyjabber and on Prosody.

The AMS and DF run in a `magarro up` process; the agents under test run in this process or in
member processes. Each exchange is written above its test.
"""

from __future__ import annotations

import asyncio
import time

import pytest

from magarro.ontology.agent_management import (
    AGENT_MANAGEMENT, AgentState, AmsAgentDescription, DfAgentDescription, DfNotification,
    Deregister, Failed, FailureReason, Modify, NotificationEvent, Register, Result, Search,
    ServiceDescription,
)
from magarro.platform.membership import search_df

pytestmark = pytest.mark.slow
ONTOLOGY = AGENT_MANAGEMENT.name
HEARTBEAT_TIMEOUT = 1.5  # the platform process's (conftest.py)


def _offer(name: str, type: str, lease: float | None = None) -> DfAgentDescription:
    return DfAgentDescription(name=name, services=(ServiceDescription(type=type),),
                              lease_time=lease)


async def _eventually(predicate, timeout: float, step: float = 0.1):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = await predicate()
        if value:
            return value
        await asyncio.sleep(step)
    return await predicate()


async def test_df__duplicate_registration__failure_already_registered(platform, client):
    # a: register -> inform done; a: register again -> failure (already-registered)
    a = await client()
    first = await a.request(platform.df, Register(description=_offer(a.address, "dup")),
                            ontology=ONTOLOGY)
    second = await a.request(platform.df, Register(description=_offer(a.address, "dup")),
                             ontology=ONTOLOGY)
    assert first.ok
    assert second.kind == "failed"
    assert second.content == Failed(reason=FailureReason.ALREADY_REGISTERED,
                                    detail=f"{a.address} is registered")


async def test_ams__duplicate_registration__failure_already_registered(platform, client):
    a = await client(admitted=False)
    action = Register(description=AmsAgentDescription(name=a.address))
    token = (("X-join-token", platform.token),)
    assert (await a.request(platform.ams, action, ontology=ONTOLOGY, user_params=token)).ok
    again = await a.request(platform.ams, action, ontology=ONTOLOGY, user_params=token)
    assert again.kind == "failed" and again.content.reason is FailureReason.ALREADY_REGISTERED


async def test_df__deregister_unknown_agent__failure_not_registered(platform, client):
    a = await client()
    outcome = await a.request(platform.df, Deregister(description=DfAgentDescription(
        name=a.address)), ontology=ONTOLOGY)
    assert outcome.kind == "failed" and outcome.content.reason is FailureReason.NOT_REGISTERED


async def test_df__modify_of_another_agents_entry__refused_unauthorised(platform, client):
    a, b = await client("a"), await client("b")
    assert (await a.request(platform.df, Register(description=_offer(a.address, "own")),
                            ontology=ONTOLOGY)).ok
    outcome = await b.request(platform.df, Modify(description=_offer(a.address, "stolen")),
                              ontology=ONTOLOGY)
    assert outcome.kind == "refused" and outcome.content.reason is FailureReason.UNAUTHORISED


async def test_df__search_with_max_results_two__two_of_three_found(platform, client):
    kind = f"max-{time.monotonic_ns()}"
    agents = [await client(f"m{i}") for i in range(3)]
    for agent in agents:
        assert (await agent.request(platform.df, Register(description=_offer(agent.address,
                                                                               kind)),
                                    ontology=ONTOLOGY)).ok
    template = DfAgentDescription(services=(ServiceDescription(type=kind),))
    found = await search_df(agents[0], platform.df, template, max_results=2)
    everything = await search_df(agents[0], platform.df, template)
    assert len(found) == 2 and len(everything) == 3


async def test_df__lease_expires__entry_removed_and_renewal_keeps_the_other(platform, client):
    # a and b register with a 1 s lease; b renews (modify) every 0.4 s; after 1.8 s only b is left
    kind = f"lease-{time.monotonic_ns()}"
    a, b = await client("a"), await client("b")
    for agent in (a, b):
        assert (await agent.request(platform.df, Register(description=_offer(
            agent.address, kind, lease=1.0)), ontology=ONTOLOGY)).ok
    for _ in range(4):
        await asyncio.sleep(0.45)
        assert (await b.request(platform.df, Modify(description=_offer(b.address, kind, 1.0)),
                                ontology=ONTOLOGY)).ok
    found = await search_df(a, platform.df, DfAgentDescription(services=(
        ServiceDescription(type=kind),)))
    assert [e.name for e in found] == [b.address]


async def test_df__subscriber__notified_of_registration_and_deregistration(platform, client):
    # s: subscribe(search type=K) -> agree; a: register K -> s gets inform(registered);
    # a: deregister -> s gets inform(deregistered)
    kind = f"sub-{time.monotonic_ns()}"
    s, a = await client("s"), await client("a")
    notes: asyncio.Queue = asyncio.Queue()
    handle = await s.subscribe(platform.df, Search(description=DfAgentDescription(
        services=(ServiceDescription(type=kind),))), ontology=ONTOLOGY,
        on_inform=lambda incoming: notes.put_nowait(incoming.content))
    assert handle.active
    assert (await a.request(platform.df, Register(description=_offer(a.address, kind)),
                            ontology=ONTOLOGY)).ok
    assert (await a.request(platform.df, Deregister(description=_offer(a.address, kind)),
                            ontology=ONTOLOGY)).ok
    first = await asyncio.wait_for(notes.get(), 5)
    second = await asyncio.wait_for(notes.get(), 5)
    assert isinstance(first, DfNotification) and first.event is NotificationEvent.REGISTERED
    assert first.description.name == a.address
    assert second.event is NotificationEvent.DEREGISTERED
    assert (await handle.cancel()).kind in ("cancelled", "done")


async def test_member_process__killed_with_sigkill__gone_from_ams_and_df(platform, client,
                                                                         start_member):
    # member process joins (AMS register, directed presence, DF register with heartbeat);
    # SIGKILL -> presence unavailable (Prosody) or silence (both) -> AMS: gone, DF: entry removed
    kind = f"kill-{time.monotonic_ns()}"
    jid, member = start_member(type=kind)
    observer = await client("observer")
    template = DfAgentDescription(services=(ServiceDescription(type=kind),))
    assert [e.name for e in await search_df(observer, platform.df, template)] == [jid]
    killed = time.monotonic()
    member.kill()

    async def df_empty():
        return not await search_df(observer, platform.df, template)

    assert await _eventually(df_empty, timeout=HEARTBEAT_TIMEOUT + 3)
    elapsed = time.monotonic() - killed
    outcome = await observer.request(platform.ams, Search(description=AmsAgentDescription(
        name=jid)), ontology=ONTOLOGY)
    assert isinstance(outcome.content, Result)
    assert [e.state for e in outcome.content.items] == [AgentState.GONE]
    assert elapsed < HEARTBEAT_TIMEOUT + 3
    if platform.endpoint.kind == "prosody":  # presence, not the heartbeat, told the AMS
        assert elapsed < HEARTBEAT_TIMEOUT / 2


async def test_df__malformed_content__not_understood_names_the_problem(platform, client):
    # request with content {"@type":"register"} (no description) -> not-understood "description"
    a = await client()
    outcome = await a.request(platform.df, '{"@type":"register"}', ontology=ONTOLOGY)
    assert outcome.kind == "not-understood"
    assert "description" in outcome.reason


async def test_member__dropped_by_the_platform_while_alive__registers_again_on_heartbeat(
        platform, client):
    # a joins (lease 0.6 s, heartbeat 0.3 s); its DF entry is removed behind its membership's
    # back (as when the AMS marks a paused agent gone); its next DF renewal fails
    # not-registered and it registers again
    from magarro.platform.membership import join

    kind = f"again-{time.monotonic_ns()}"
    a = await client("a", admitted=False)
    membership = await join(a, platform.ams, services=(ServiceDescription(type=kind),),
                            lease=0.6, heartbeat=0.3, token=platform.token)
    template = DfAgentDescription(services=(ServiceDescription(type=kind),))
    observer = await client("observer")
    assert (await a.request(platform.df, Deregister(description=DfAgentDescription(
        name=a.address)), ontology=ONTOLOGY)).ok  # its own entry, gone

    async def back():
        return [e.name for e in await search_df(observer, platform.df, template)]

    assert await _eventually(back, timeout=3) == [a.address]
    await membership.leave()


async def test_member_process__sigstop_then_sigcont__gone_then_back(platform, client,
                                                                    start_member):
    # SIGSTOP: presence stays available on both servers, only the heartbeat's silence tells
    # -> AMS: gone, DF: entry removed; SIGCONT: the next heartbeat registers it again
    import signal

    kind = f"stop-{time.monotonic_ns()}"
    jid, member = start_member(type=kind, lease=2.0)
    observer = await client("observer")
    template = DfAgentDescription(services=(ServiceDescription(type=kind),))

    async def names():
        return [e.name for e in await search_df(observer, platform.df, template)]

    member.send(signal.SIGSTOP)
    assert await _eventually(lambda: _negate(names), timeout=HEARTBEAT_TIMEOUT + 3)
    member.send(signal.SIGCONT)
    assert await _eventually(names, timeout=5) == [jid]


async def _negate(predicate):
    return not await predicate()
