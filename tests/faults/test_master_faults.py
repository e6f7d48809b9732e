"""Issue 11, items 7 (the Master never waits on an agent that has not agreed), 8 (a work id is
never poisoned), 11 (a Blackboard that cannot write stops the work) and 13 (an agent that
recovered from a hang gets work again; the report counts everyone who took part).

The Master's own code runs here with its conversations answered by a scripted platform (the
DF, the Blackboard, the agents): `request` is replaced by a function that answers as they would.
Item 7 also runs over a real XMPP server (`test_request__silent_responder...`)."""

from __future__ import annotations

import asyncio
import time
from types import SimpleNamespace

import pytest

from magarro.agents.blob_store import BlobClient
from magarro.agents.master import MasterAgent, Services, WorkError, _keep_first_analysis, _Run
from magarro.agents.master_report import work_report
from magarro.agents.work_progress import WorkProgress
from magarro.ontology.agent_management import AGENT_MANAGEMENT, Register, DfAgentDescription
from magarro.ontology.blackboard import BbAssign, BbError, BbErrorReason, BbRelease, BbRows
from magarro.ontology.rendering import (
    Analysis, BlobRef, ProfileReport, Rectangle, TaskOutline,
    WorkAnnouncement, WorkRequest,
)
from magarro.platform.acl import AclMessage, Performative as P
from magarro.platform.agent import FipaAgent
from magarro.platform.interaction import Incoming, Outcome
from magarro.ontology.baseline import Baseline

SCENE = BlobRef(url="http://127.0.0.1:1/blobs/" + "a" * 64, sha256="a" * 64, size=10)


def _analysis(work_id="w-1", tasks=2, seconds=0.0) -> Analysis:
    return Analysis(work_id=work_id, image_width=8 * tasks, image_height=8,
                    baseline=Baseline(spp=4, max_depth=4), seconds=seconds, tasks=tuple(
                        TaskOutline(task_id=str(i), rect=Rectangle(x=8 * i, y=0, width=8,
                                                                    height=8), complexity=0.5)
                        for i in range(tasks)))


def _master(tmp_path) -> MasterAgent:
    return MasterAgent("master-t@localhost", "pw", blobs=BlobClient(None), state_dir=tmp_path,
                       services=Services(df="df@localhost", analyst="analyst@localhost",
                                         blackboard="bb@localhost",
                                         repository_url="http://127.0.0.1:1"), recorder=None)


def _run(work_id="w-1") -> _Run:
    analysis = _analysis(work_id)
    return _Run(WorkRequest(work_id=work_id, scene=SCENE), analysis,
                WorkProgress({t.task_id: t.complexity for t in analysis.tasks}))


# -- item 13: a recovered agent gets work again; the report counts it -------------------------

async def test_master__agent_leaves_the_df_and_comes_back__announced_again_and_counted(tmp_path):
    # a, b profile; b hangs (the AMS marks it gone, the DF drops it); b resumes and registers
    # again --> the Master announces the work to b again, b bids again, the report names a and b
    master, run = _master(tmp_path), _run()
    present = {"a@localhost", "b@localhost"}
    announced = []

    async def render_agents():
        return sorted(present)

    async def request(to, content, **kwargs):
        if isinstance(content, WorkAnnouncement):
            announced.append(to)
            return Outcome("done", None, ProfileReport(work_id=run.work.work_id, vcp=1.0), True)
        return Outcome("done", None, BbRows(rows=(), total=0), True)

    master.render_agents, master.request = render_agents, request
    run.agents.update(present)
    run.took_part.update(present)
    run.announced.update(present)
    run.progress.award("1", "b@localhost", 1.0)
    present.discard("b@localhost")                  # b hangs past the AMS's timeout
    await master._check_liveness(run)
    assert run.agents == {"a@localhost"} and "1" in run.progress.open   # its task went back
    present.add("b@localhost")                      # b resumed and joined the DF again
    await master._check_liveness(run)
    assert announced == ["b@localhost"]
    assert run.agents == {"a@localhost", "b@localhost"}     # b bids in the next rounds
    assert "b@localhost came back to the work" in run.progress.events
    await master._check_liveness(run)
    assert announced == ["b@localhost"]             # once per return, not at every check


def test_report__agent_gone_at_the_end__still_counted(tmp_path):
    run = _run()
    run.took_part.update({"a@localhost", "b@localhost"})
    run.agents = {"a@localhost"}                    # b died after rendering its tiles
    composition = SimpleNamespace(rejected=(), uncovered_pixels=0)
    assert work_report(run, composition, seconds=1.0)["agents"] == ["a@localhost",
                                                                     "b@localhost"]


# -- item 8: a work id is never poisoned ------------------------------------------------------

async def test_master__same_work_twice_at_once__second_refused_while_the_first_runs(tmp_path):
    master = _master(tmp_path)
    work = WorkRequest(work_id="w-twice", scene=SCENE)
    msg = AclMessage(performative=P.REQUEST, sender="user-1@localhost",
                     receivers=(master.address,))
    first = await master._on_request(Incoming(message=msg, content=work))
    second = await master._on_request(Incoming(message=msg, content=work))
    assert first.performative == "agree"
    assert second.performative == "refuse" and "already running" in second.content.reason


def test_saved_analysis__two_masters_analysed_at_once__the_first_wins_for_both(tmp_path):
    # two farms (or two requests) analysed the same work id: their partitions differ (the
    # importance pass is timed); both must create the Blackboard's tasks from one of them
    saved = tmp_path / "works" / "w-1.analysis.json"
    first, second = _analysis(tasks=2, seconds=1.0), _analysis(tasks=3, seconds=2.0)
    assert _keep_first_analysis(saved, first) == first
    assert _keep_first_analysis(saved, second) == first
    assert [p.name for p in saved.parent.iterdir()] == ["w-1.analysis.json"]


async def test_master__blackboard_holds_other_tasks__clear_refusal_naming_the_state(tmp_path):
    master, run = _master(tmp_path), _run()

    async def request(to, content, **kwargs):
        return Outcome("failed", None, BbError(reason=BbErrorReason.CONFLICT,
                                               detail="work w-1 exists with other tasks"))

    master.request = request
    with pytest.raises(WorkError, match="with other tasks than its saved analysis .*--state"):
        await master._create_on_blackboard(run)


# -- item 11: a Blackboard that cannot write stops the work ------------------------------------

async def test_master__blackboard_disk_full__work_stops_with_that_reason(tmp_path):
    master, run = _master(tmp_path), _run()
    writes = []

    async def request(to, content, **kwargs):
        writes.append(type(content).__name__)
        if isinstance(content, (BbAssign, BbRelease)):
            return Outcome("failed", None, BbError(
                reason=BbErrorReason.INTERNAL_ERROR,
                detail="disk full: the Blackboard cannot write /state/blackboard.sqlite3"))
        return Outcome("done", None, BbRows(rows=(), total=0))

    async def render_agents():
        return ["a@localhost"]

    master.request, master.render_agents = request, render_agents
    await master._bb(BbAssign(id_work="w-1", id_task="0", agent="a@localhost"), run)
    started = time.monotonic()
    with pytest.raises(WorkError, match="the Blackboard failed: disk full"):
        await asyncio.wait_for(master._auction_until_done(run), 10)
    assert time.monotonic() - started < 2 and writes == ["BbAssign"]   # no retry loop


def test_master__state_disk_full__named_with_the_free_bytes(tmp_path, small_disk):
    from fault_helpers import fill

    disk = small_disk("128k")
    fill(disk)
    master = _master(disk)
    assert master._storage_full().startswith(f"the disk of the state folder {disk} is full")
    assert _master(tmp_path)._storage_full() == ""


# -- item 7: never wait on an agent that has not agreed ---------------------------------------

async def test_request__silent_responder__ends_at_the_agree_timeout_not_the_deadline(
        embedded_xmpp):
    # a DF registrant that is not there (its session ended; the server drops what is sent to
    # it): a request with a 600 s deadline and a 1 s agree timeout ends after about 1 s
    asker = FipaAgent(embedded_xmpp.unique_jid("master"), "pw", port=embedded_xmpp.port,
                      recorder=None)
    await asker.start(auto_register=True)
    try:
        started = time.monotonic()
        outcome = await asker.request(embedded_xmpp.unique_jid("silent"),
                                      Register(description=DfAgentDescription()),
                                      ontology=AGENT_MANAGEMENT.name, timeout=600,
                                      agree_timeout=1.0)
        assert outcome.kind == "timed-out" and "no agree" in outcome.reason
        assert time.monotonic() - started < 3
    finally:
        await asker.stop()


async def test_master__silent_df_registrant__profiling_goes_on_without_it(tmp_path):
    # DF: a (answers) and silent (never answers) --> the announcement to silent ends at the
    # agree timeout; the work goes on with a, and the report says silent did not take part
    master, run = _master(tmp_path), _run()
    master.agree_timeout = 0.5

    async def render_agents():
        return ["a@localhost", "silent@localhost"]

    async def request(to, content, *, agree_timeout=None, **kwargs):
        if to == "silent@localhost":
            await asyncio.sleep(agree_timeout)
            return Outcome("timed-out", None, None, False, "no agree nor any answer in time")
        return Outcome("done", None, ProfileReport(work_id="w-1", vcp=1.0), True)

    master.render_agents, master.request = render_agents, request
    started = time.monotonic()
    await master._announce(run)
    assert time.monotonic() - started < 2
    assert run.agents == {"a@localhost"}
    assert any(e.startswith("silent@localhost did not take part: timed-out")
               for e in run.progress.events)
