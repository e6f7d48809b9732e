"""Issue 14's capability test, end to end: real render agents over the embedded XMPP server.
A work that requires a tag no agent has waits, saying so (the Master's `waiting_for` and the
progress line of `magarro render`), and completes once an agent with that tag joins; the
untagged agent is never announced the work nor sent a cfp. An agent that fails 3 tasks of a
work gets no cfp of it afterwards. Small images, few samples."""

from __future__ import annotations

import asyncio
import json
import os
import subprocess
import sys
import time

import pytest

from magarro.agents.progress_line import progress_text
from magarro.agents.failure_record import FailureRecord
from magarro.agents.farm import RenderFarm
from magarro.agents.render_agent import RenderAgent
from magarro.agents.scene_package import pack_scene
from magarro.ontology.rendering import FailureKind, Level, Requirement, WorkRequest, WorkResult
from magarro.platform.launcher import start_agent
from magarro.platform.tracing import read_trace
from magarro.platform.xmpp_server import XmppEndpoint
from magarro.scenes import Baseline

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]

WAITING = "no agent with tag gpu"


async def _until(condition, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f"not within {timeout} s: {what}"
        await asyncio.sleep(0.1)


async def test_work_requiring_tag_no_agent_has__waits_saying_so__completes_once_one_joins(tmp_path):
    # plain agent only: work requires gpu -> waiting_for "no agent with tag gpu", no
    # announcement, no cfp; an agent with --tag gpu joins -> DF notifies the Master -> the work
    # completes, every task by the gpu agent; the trace checks clean
    async with RenderFarm(agents=1, threads=1, runs_root=tmp_path) as farm, \
            farm.client() as client:
        plain = farm.agent_processes()[0][0]
        ref = await client.store(pack_scene("cornell", width=24, height=24,
                                            baseline=Baseline(spp=4, max_depth=3)))
        work = WorkRequest(work_id=f"w-{os.urandom(6).hex()}", scene=ref, scene_name="cornell",
                           tasks=4, optimisation=Level.N, requires=Requirement(tags=("gpu",)))
        statuses = []
        render = asyncio.ensure_future(client.render(work, timeout=240,
                                                     on_progress=statuses.append))
        runs = farm._master.runs
        await _until(lambda: work.work_id in runs and runs[work.work_id].waiting_for == WAITING,
                     60, "the Master says the work waits for a gpu agent")
        await _until(lambda: any(s.waiting_for == WAITING for s in statuses), 15,
                     "the progress line says it")
        line = next(progress_text(s, 1.0) for s in statuses if s.waiting_for)
        assert line.startswith("waiting") and WAITING in line
        await asyncio.sleep(2.0)   # a few liveness rounds: the work still waits, nothing sent
        assert not render.done() and runs[work.work_id].announced == set()

        farm.render_agents.start(1, threads=1, tags=("gpu",))
        gpu = farm.agent_processes()[1][0]
        outcome = await asyncio.wait_for(render, 240)
        assert outcome.ok and isinstance(outcome.content, WorkResult), outcome
        report = json.loads(await client.fetch(outcome.content.report))
        assert {t["agent"] for t in report["per_task"]} == {gpu}
        assert farm._master.capabilities[gpu].tags == ("gpu",)
        assert farm._master.capabilities[plain].tags == ()
        trace_path = farm.info.trace_path

    sent_to_plain = [r for r in read_trace(trace_path) if r["event"] == "send"
                     and plain in r["receivers"] and work.work_id in r["content"]]
    assert sent_to_plain == [], [r["performative"] for r in sent_to_plain]
    check = subprocess.run([sys.executable, "-m", "magarro.agents.cli", "trace", "check",
                            str(trace_path)], capture_output=True, text=True, timeout=120)
    assert check.returncode == 0, check.stdout + check.stderr


class _FlakyAgent(RenderAgent):
    """A real render agent with a fault injected: its 1st, 3rd and 4th tasks fail. A success
    between keeps its credits above the bar (never 3 failures in a row, credit above -6), so
    only the cut-off can stop it."""

    awarded = 0

    async def _render(self, task):
        self.awarded += 1
        if self.awarded in (1, 3, 4):
            return self._failed(task, None, FailureKind.RENDER_ERROR, "injected fault")
        return await super()._render(task)


async def test_agent_failing_three_tasks_of_a_work__no_cfp_of_it_afterwards__another_finishes(
        tmp_path):
    # flaky alone: fail, ok, fail, fail -> cut off (3 of this work): no cfp to it afterwards;
    # a plain agent joins and finishes the work; the farm's record (state folder) remembers it
    from magarro.render.variant import select_variant
    from magarro.rules.expert import Expert

    select_variant(None)
    state = tmp_path / "state"
    async with RenderFarm(agents=0, threads=1, runs_root=tmp_path, state_dir=state) as farm, \
            farm.client() as client:
        endpoint = farm.info.endpoint
        jid = endpoint.jid(f"flaky-{os.urandom(3).hex()}")
        flaky = _FlakyAgent(jid, XmppEndpoint.password_for(jid), port=endpoint.port,
                            ams=farm.info.ams, vcp=1.0, expert=Expert.from_file(),
                            work_dir=tmp_path / "flaky", token=farm.join_token, threads=1)
        await start_agent(flaky, endpoint)
        try:
            await asyncio.wait_for(asyncio.shield(flaky.joined), 15)
            ref = await client.store(pack_scene("cornell", width=32, height=32,
                                                baseline=Baseline(spp=8, max_depth=3)))
            work = WorkRequest(work_id=f"w-{os.urandom(6).hex()}", scene=ref, tasks=8,
                               optimisation=Level.VS)
            render = asyncio.ensure_future(client.render(work, timeout=240))
            failures = farm._master.failures
            await _until(lambda: failures.cut_off(work.work_id), 60, "the flaky agent cut off")
            await asyncio.sleep(1.5)           # rounds go on: none of them calls the flaky agent
            farm.render_agents.start(1, threads=1)
            plain = farm.agent_processes()[0][0]
            outcome = await asyncio.wait_for(render, 240)
        finally:
            await flaky.stop()
        assert outcome.ok and isinstance(outcome.content, WorkResult), outcome
        report = json.loads(await client.fetch(outcome.content.report))
        trace_path = farm.info.trace_path
    name = flaky.address
    assert FailureRecord(state).cut_off(work.work_id) == {name}
    assert any("not offered its tasks again" in e for e in report["events"])
    assert flaky.awarded == 4
    assert {t["agent"] for t in report["per_task"]} == {name, plain}
    records = [r for r in read_trace(trace_path) if r["event"] == "send"
               and work.work_id in r["content"]]
    failed = [r["t"] for r in records if r["sender"] == name and r["performative"] == "failure"]
    cfps = [r["t"] for r in records if r["performative"] == "cfp" and name in r["receivers"]]
    assert len(failed) == 3
    assert all(t < failed[-1] for t in cfps), "a cfp went to the agent after it was cut off"
