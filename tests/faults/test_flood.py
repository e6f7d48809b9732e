"""Issue 11, item 14: a flood of 2000 messages from one sender does not hold up everyone else.
The DF runs in its own process (`magarro up --xmpp` on each of the session's servers); the
flooder and the asker are agents of this process. Side by side, the same flood against a DF
whose flow control is off (`MAGARRO_FLOW_RATE=0`) shows what it prevents."""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

from magarro.ontology.agent_management import AGENT_MANAGEMENT, DfAgentDescription, Search
from magarro.platform.acl import AclMessage, Performative as P, new_id
from magarro.platform.agent import FipaAgent
from magarro.platform.flow_control import BURST, RATE, FlowControl
from magarro.platform.membership import join
from magarro.platform.protocols import request
from magarro.platform.tracing import read_trace

FLOOD = 2000
SETTLE_S = 0.5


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


async def _search_during_flood(xmpp, tmp_path, **env) -> tuple[float, float, int]:
    """(seconds of a DF search when idle, right after a flood of FLOOD requests, and how many of
    the flood's requests the DF had answered before it answered that search)."""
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
        content = AGENT_MANAGEMENT.encode(Search(description=DfAgentDescription()))
        for _ in range(FLOOD):
            await flooder.send_acl(AclMessage(
                performative=P.REQUEST, sender=flooder.address, receivers=(df,),
                content=content, ontology=AGENT_MANAGEMENT.name, protocol=request.NAME,
                conversation_id=new_id("c-"), reply_with=new_id("w-")))
        await asyncio.sleep(SETTLE_S)    # the flood is at the DF (not overtaken by the search)
        during = await search()
    finally:
        for agent in (flooder, asker):
            await agent.stop()
        os.killpg(process.pid, signal.SIGKILL)
        process.wait(5)
    return idle, during, _answered_before_last_search(trace, df, asker.address)


@pytest.mark.slow
async def test_df__flood_of_2000_from_one_sender__others_searches_stay_fast(xmpp, tmp_path):
    # 2000 requests from one sender, then one search from another: without flow control the
    # DF answers the whole flood first (first come, first served); with it, the search passes
    # after the flood's burst and what its rate let through meanwhile
    idle, during, ahead = await _search_during_flood(xmpp, tmp_path)
    _, unprotected, ahead_unprotected = await _search_during_flood(xmpp, tmp_path,
                                                                   MAGARRO_FLOW_RATE="0")
    print(f"DF search on {xmpp.kind}: {idle:.3f} s idle; right after a flood of {FLOOD}: "
          f"{during:.3f} s with flow control ({ahead} flood requests answered before it), "
          f"{unprotected:.3f} s without ({ahead_unprotected})")
    assert ahead < BURST + RATE * (SETTLE_S + during + 1.0)   # the burst, then the rate
    # without: behind all of the flood that had reached the DF (pyjabber relays all 2000 at
    # once; Prosody paces a client, so part of the flood was still on its way there)
    assert ahead_unprotected > 2 * ahead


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
