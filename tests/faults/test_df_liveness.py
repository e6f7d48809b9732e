"""Issue 11, item 7: a DF entry ends with its owner: at once when the owner's session ends (it
sent the DF directed presence, as `membership.join` does), and within the DF's longest lease
when nothing tells (a 24 h lease once outlived its owner by 15 minutes). The Master's side (it
never waits on an agent that has not agreed) is in test_master_faults.py."""

from __future__ import annotations

import asyncio
import time

from magarro.ontology.agent_management import (
    AGENT_MANAGEMENT, DfAgentDescription, Register, Search, ServiceDescription,
)
from magarro.platform.agent import FipaAgent
from magarro.platform.df import DfAgent
from magarro.platform.directory import MAX_LEASE_S, YellowPages

ONTOLOGY = AGENT_MANAGEMENT.name
RENDER = ServiceDescription(type="render")


def test_yellow_pages__day_long_lease_asked__capped_at_the_longest_lease():
    pages, entry = YellowPages().register(
        "a@x", DfAgentDescription(name="a@x", services=(RENDER,), lease_time=86400.0),
        now=0.0, wall_now=1000.0)
    assert entry.lease_time == MAX_LEASE_S <= 120.0
    assert pages.expired(MAX_LEASE_S) == ("a@x",)


async def _names(asker: FipaAgent, df: DfAgent) -> list[str]:
    outcome = await asker.request(df.address, Search(description=DfAgentDescription(
        services=(RENDER,))), ontology=ONTOLOGY)
    return [item.name for item in outcome.content.items]


async def test_df__owner_session_ends__entry_gone_with_its_presence_or_lease(xmpp):
    # owner registers (asking a 1 h lease; this DF grants at most 2 s), sends the DF directed
    # presence, then its session ends --> Prosody tells the DF at once; pyjabber never tells
    # (docs/measured-facts.md#xmpp-servers), so there the capped lease ends it
    df = DfAgent(xmpp.unique_jid("df"), "pw", port=xmpp.port, recorder=None, max_lease=2.0)
    owner = FipaAgent(xmpp.unique_jid("owner"), "pw", port=xmpp.port, recorder=None)
    asker = FipaAgent(xmpp.unique_jid("asker"), "pw", port=xmpp.port, recorder=None)
    for agent in (df, owner, asker):
        await agent.start(auto_register=True)
    try:
        # over XMPP (the full JID), as from another process
        done = await owner.request(str(df.client.boundjid.full), Register(
            description=DfAgentDescription(name=owner.address, services=(RENDER,),
                                           lease_time=3600.0)), ontology=ONTOLOGY)
        assert done.ok and done.content.description.lease_time == 2.0
        owner.client.send_presence(pto=df.address)
        await asyncio.sleep(0.3)
        assert await _names(asker, df) == [owner.address]
        await owner.stop()
        started = time.monotonic()
        while await _names(asker, df) and time.monotonic() - started < 5:
            await asyncio.sleep(0.05)
        gone_after = time.monotonic() - started
        assert await _names(asker, df) == []
        assert gone_after < (1.0 if xmpp.kind == "prosody" else 2.5)
    finally:
        for agent in (asker, df):
            await agent.stop()
