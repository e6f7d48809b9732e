"""Issue 11, item 14: a flood of 2000 messages from one sender does not hold up everyone else.
The DF runs in its own process (`magarro up --xmpp` on each of the session's servers); the
flooder and the asker are agents of this process. Side by side, the same flood against a DF
whose flow control is off (`MAGARRO_FLOW_RATE=0`) shows what it prevents.

No sleeps and no ratios of times: the search is sent once the whole flood has been routed to the
DF (an XMPP ping to the server on the flooder's own stream, answered after the server has
routed every stanza before it: RFC 6120 10.1, in-order processing), so the flood is ahead of
the search at the DF's intake in both runs; what the DF answered before it is read from the
DF's trace (counts), against a bound of the flow's burst and rate over the seconds measured."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import uuid
from xml.etree import ElementTree
from pathlib import Path

import pytest

from magarro.ontology.agent_management import AGENT_MANAGEMENT, DfAgentDescription, Search
from magarro.platform import codec
from magarro.platform.acl import AclMessage, Performative as P
from magarro.platform.agent import FipaAgent
from magarro.platform.flow_control import BURST, RATE, FlowControl
from magarro.platform.membership import join
from magarro.platform.protocols import request
from magarro.platform.tracing import read_trace

FLOOD = 2000


def _platform(xmpp, tmp_path, **env) -> tuple[subprocess.Popen, str, str, Path, str]:
    """`magarro up` in its own process: (process, the AMS's and the DF's JIDs, its trace file,
    its join token)."""
    tag = uuid.uuid4().hex[:8]
    process = subprocess.Popen(
        [sys.executable, "-m", "magarro.agents.cli", "up", "--xmpp",
         f"{xmpp.domain}:{xmpp.port}", "--ams-name", f"ams-{tag}", "--df-name", f"df-{tag}",
         "--runs", str(tmp_path)], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
        text=True, start_new_session=True, env={**os.environ, **env})
    line = process.stdout.readline()
    assert line.startswith("platform up:")
    fields = dict(part.split("=", 1) for part in line.split()[2:] if "=" in part)
    return (process, xmpp.jid(f"ams-{tag}"), xmpp.jid(f"df-{tag}"), Path(fields["trace"]),
            Path(fields["token-file"]).read_text().strip())


def _answered_before_last_search(trace: Path, df: str, asker: str) -> int:
    """How many answers the DF sent to others before its last answer to `asker` (the DF's own
    order of work: its trace records, written as it sends)."""
    sent = [r["receivers"][0] for r in read_trace(trace)
            if r["event"] == "send" and r["agent"] == df and r["performative"] == "inform"]
    last = len(sent) - 1 - sent[::-1].index(asker)
    return sum(1 for to in sent[:last] if to != asker)


def _flood_stanzas(flooder: FipaAgent, df: str, count: int) -> list[str]:
    """`count` DF search requests from `flooder` as the XML its client sends (one encoded
    through the codec, the others with their own conversation and reply ids). Written raw, the
    flood leaves in milliseconds: sent one by one through `send_acl` (encoded, traced,
    serialised each), it took this process 3-19 s under load (load 5-11), during which the
    DF's rate let 300-1600 of it through and the asker's heartbeats waited (the AMS, 10 s
    without one, dropped the asker and the DF refused its search)."""
    marker = "flood0000000000"
    [message] = codec.to_spade(AclMessage(
        performative=P.REQUEST, sender=flooder.address, receivers=(df,),
        content=AGENT_MANAGEMENT.encode(Search(description=DfAgentDescription())),
        ontology=AGENT_MANAGEMENT.name, protocol=request.NAME,
        conversation_id=f"c-{marker}", reply_with=f"w-{marker}"), f"m-{marker}")
    xml = str(message.prepare(flooder.client))
    assert xml.count(marker) >= 3, xml     # the ids are in the stanza, to be made unique
    return [xml.replace(marker, f"flood{i:010d}") for i in range(count)]


async def _routed_by_server(agent: FipaAgent, domain: str) -> None:
    """Returns once the server has routed every stanza `agent` sent before: it answers a ping
    on the agent's stream only after those (the server processes one stream's stanzas in order
    and routes a message to a local session as it processes it; so does pyjabber)."""
    iq = agent.client.Iq()
    iq["type"], iq["to"] = "get", domain
    iq.append(ElementTree.Element("{urn:xmpp:ping}ping"))
    await iq.send(timeout=60)


async def _search_during_flood(xmpp, tmp_path, **env) -> tuple[float, float, float, int]:
    """(seconds of a DF search when idle; seconds of one sent once a flood of FLOOD requests
    has reached the DF; seconds from the flood's first request to that search's answer; how
    many of the flood's requests the DF answered before that search)."""
    process, ams, df, trace, token = _platform(xmpp, tmp_path, **env)
    flooder = FipaAgent(xmpp.unique_jid("flood"), "pw", port=xmpp.port, recorder=None)
    asker = FipaAgent(xmpp.unique_jid("ask"), "pw", port=xmpp.port, recorder=None)
    for agent in (flooder, asker):   # both admitted: the DF serves only admitted agents
        await agent.start(auto_register=True)
        await join(agent, ams, token=token)
    try:
        async def search() -> float:
            started = time.monotonic()
            outcome = await asker.request(df, Search(description=DfAgentDescription()),
                                          ontology=AGENT_MANAGEMENT.name, timeout=60)
            assert outcome.ok
            return time.monotonic() - started

        idle = await search()
        flood = _flood_stanzas(flooder, df, FLOOD)
        flood_started = time.monotonic()
        for stanza in flood:
            flooder.client.send_raw(stanza)
        await _routed_by_server(flooder, xmpp.domain)   # the flood is ahead of the search
        during = await search()
        since_flood = time.monotonic() - flood_started
    finally:
        for agent in (flooder, asker):
            await agent.stop()
        os.killpg(process.pid, signal.SIGKILL)
        process.wait(5)
    return idle, during, since_flood, _answered_before_last_search(trace, df, asker.address)


@pytest.mark.slow
async def test_df__flood_of_2000_from_one_sender__others_searches_stay_fast(xmpp, tmp_path):
    # 2000 requests from one sender, all routed to the DF, then one search from another:
    # without flow control the DF answers the whole flood first (first come, first served);
    # with it, the search passes after the flood's burst and what its rate let through
    idle, during, since_flood, ahead = await _search_during_flood(xmpp, tmp_path)
    _, unprotected, _, ahead_unprotected = await _search_during_flood(
        xmpp, tmp_path, MAGARRO_FLOW_RATE="0")
    print(f"DF search on {xmpp.kind}: {idle:.3f} s idle; after a flood of {FLOOD}: "
          f"{during:.3f} s with flow control ({ahead} flood requests answered before it, "
          f"{since_flood:.3f} s after the flood began), {unprotected:.3f} s without "
          f"({ahead_unprotected})")
    # the DF's bucket filled at most from its first flood request to the search's arrival,
    # both inside the seconds measured here
    assert ahead <= BURST + RATE * since_flood
    assert ahead < FLOOD
    assert ahead_unprotected == FLOOD   # all of the flood was ahead of it, and answered first


def test_flow_control__burst_then_rate__order_kept_and_others_unaffected():
    flow = FlowControl(rate=10, burst=3, backlog=4)
    verdicts = [flow.admit("flood", 0.0, i) for i in range(8)]
    assert verdicts == ["pass"] * 3 + ["wait"] * 4 + ["drop"]
    assert flow.admit("other", 0.0, "x") == "pass"       # another sender is not held up
    assert flow.next_release(0.0) == pytest.approx(0.1)
    assert flow.release(0.05) == []
    assert flow.release(0.25) == [("flood", 3), ("flood", 4)]   # 10 per second, in order
    assert flow.admit("flood", 0.25, 8) == "wait"         # behind its own backlog, never ahead
    assert [m for _, m in flow.release(10.0)] == [5, 6, 8]
    assert flow.next_release(10.0) is None and flow.waiting() == 0


def test_flow_control__drops__noticed_once_per_period():
    flow = FlowControl(rate=1, burst=1, backlog=0, notice_period=5.0)
    assert flow.admit("a", 0.0) == "pass"
    assert [flow.admit("a", 0.0) for _ in range(3)] == ["drop"] * 3
    assert [flow.should_notice("a", t) for t in (0.0, 1.0, 4.9, 5.0)] == [True, False, False,
                                                                          True]


def test_flow_control__sender_table_bounded_but_waiting_ones_kept():
    flow = FlowControl(rate=1, burst=1, backlog=10, senders=3)
    flow.admit("w", 0.0)
    flow.admit("w", 0.0, "kept")                           # w has a message waiting
    for name in "abcdef":
        flow.admit(name, 0.0)
    assert flow.waiting("w") == 1
    assert flow.release(1.0) == [("w", "kept")]
