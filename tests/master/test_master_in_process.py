"""The Master in one process against scripted render agents (and a scripted Analyst, or the real
one), over the embedded XMPP server with the real AMS, DF, Blackboard and Repository: the award
order, a failed task awarded again, credits, refusals, malformed, late and silent replies, an
agent that joins late, a work resumed from the Blackboard, the user's RenderClient, and the image
composed from the sums the agents shipped. The protocol the scripted agents speak is in one
place, `scripted_agents.py`."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from magarro.ontology.blackboard import TaskState
from magarro.ontology.rendering import Rules, WorkFailed, WorkResult
from tests.master.conftest import HEIGHT, TASKS, WIDTH
from tests.master.scripted_agents import (
    BAD_TILE, FAIL, LATE, MALFORMED, REFUSE, SILENT, TILE, Script,
)

pytestmark = pytest.mark.timeout(90)

RED, GREEN, BLUE, GREY = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (0.5, 0.5, 0.5)
BY_COMPLEXITY = ["t1", "t3", "t2", "t0"]


def _accepted(script: Script) -> list[str]:
    return [task for performative, task in script.log if performative == "accept-proposal"]


def _strip(image: np.ndarray, task_id: str) -> np.ndarray:
    rect = next(t.rect for t in TASKS if t.task_id == task_id)
    return image[rect.y:rect.y + rect.height, rect.x:rect.x + rect.width]


def _colour_of(agent_name: str, scripts: dict) -> tuple:
    return next(s.colour for name, s in scripts.items() if agent_name.startswith(name))


async def test_master__two_agents_bid_for_all__most_complex_first_and_image_is_their_sums(farm):
    # announce -> {a, b}: profile-report; cfp -> {a: bid all (t_est 0.05), b: bid all (0.08)}
    # --> accept a: t1 (most complex, the lower estimate wins the tie of credits), b: t3; then
    # t2 and t0 as they come free; the image's pixels are the colour of the agent of each task
    scripts = {"a": Script(colour=RED, seconds=0.05), "b": Script(colour=GREEN, seconds=0.08)}
    async with farm.agents(**scripts) as agents:
        outcome = await farm.render(farm.work(tag="order", rules=Rules.PAPER))
    assert outcome.ok and isinstance(outcome.content, WorkResult), outcome
    a, b = scripts["a"], scripts["b"]
    assert ("work-announcement", outcome.content.work_id) in a.log
    assert _accepted(a)[0] == "t1" and _accepted(b)[0] == "t3"
    assert sorted(_accepted(a) + _accepted(b)) == sorted(BY_COMPLEXITY)  # each task once

    report = await farm.report(outcome)
    rendered_by = {t["task"]: t["agent"] for t in report["per_task"]}
    rows = await farm.rows(outcome.content.work_id)
    assert {t: r.state for t, r in rows.items()} == {t: TaskState.DONE for t in BY_COMPLEXITY}
    assert {t: r.agent for t, r in rows.items()} == rendered_by
    assert set(rendered_by.values()) == {agents["a"].address, agents["b"].address}
    # a finished task earns credit: both agents' records say what they finished
    for name, agent in agents.items():
        record = report["credits"][agent.address]
        assert record["finished"] == len(_accepted(scripts[name])) and record["failed"] == 0
        assert record["credit"] > 0
    assert report["uncovered_pixels"] == 0 and report["composition"] == "sums"

    image = await farm.image(outcome)
    assert image.shape == (8, 16, 3)
    for task_id, agent in rendered_by.items():
        np.testing.assert_allclose(_strip(image, task_id), np.broadcast_to(
            _colour_of(agent.split("@")[0].split("-")[0], scripts), (8, 4, 3)), atol=1e-5)


async def test_master__task_failed__awarded_again_to_another_agent_and_failer_loses_credit(farm):
    # accept a: t1 -> failure(task-failed); t1 re-auctioned without a (it failed it before):
    # accept b: t1 -> inform; the Blackboard counts two attempts of t1, the last one b's
    scripts = {"a": Script(colour=RED, accept=(FAIL, TILE), seconds=0.05),
               "b": Script(colour=GREEN, seconds=0.08)}
    async with farm.agents(**scripts) as agents:
        outcome = await farm.render(farm.work(tag="refail", rules=Rules.PAPER))
    assert outcome.ok, outcome
    a, b = agents["a"].address, agents["b"].address
    assert _accepted(scripts["a"])[0] == "t1" and "t1" in _accepted(scripts["b"])
    assert _accepted(scripts["a"]).count("t1") == 1          # never offered t1 again
    rows = await farm.rows(outcome.content.work_id)
    assert rows["t1"].agent == b and rows["t1"].attempts == 2
    report = await farm.report(outcome)
    assert report["credits"][a]["failed"] == 1
    assert report["credits"][a]["credit"] < report["credits"][b]["credit"]
    assert any("t1: failed on " + a in e for e in report["events"]), report["events"]
    image = await farm.image(outcome)
    np.testing.assert_allclose(_strip(image, "t1"), np.broadcast_to(GREEN, (8, 4, 3)), atol=1e-5)


async def test_master__refusal_malformed_and_late_bids__only_the_good_agent_renders(
        farm, quick_rounds):
    # cfp -> {r: refuse, m: propose(no choices: not-understood), l: propose after reply-by,
    # g: bid} --> accept g, every round; r, m and l are never accepted
    scripts = {"r": Script(colour=RED, cfp=(REFUSE,)), "m": Script(colour=RED, cfp=(MALFORMED,)),
               "l": Script(colour=RED, cfp=(LATE,)), "g": Script(colour=BLUE)}
    async with farm.agents(**scripts):
        outcome = await farm.render(farm.work(tag="replies", rules=Rules.PAPER))
    assert outcome.ok, outcome
    for name in "rml":
        assert _accepted(scripts[name]) == [] and any(p == "cfp" for p, _ in scripts[name].log)
    assert _accepted(scripts["g"]) == BY_COMPLEXITY     # one at a time, most complex first
    image = await farm.image(outcome)
    np.testing.assert_allclose(image, np.broadcast_to(BLUE, image.shape), atol=1e-5)


async def test_master__tile_with_wrong_shape__counted_failed_and_rendered_again(farm):
    # accept a: t1 -> inform(tile-result, sums one row too tall): the Master's check fails it;
    # t1 goes to b; the unusable sums never reach the image
    scripts = {"a": Script(colour=RED, accept=(BAD_TILE, TILE)),
               "b": Script(colour=GREEN, seconds=0.08)}
    async with farm.agents(**scripts) as agents:
        outcome = await farm.render(farm.work(tag="badtile", rules=Rules.PAPER))
    assert outcome.ok, outcome
    report = await farm.report(outcome)
    assert report["credits"][agents["a"].address]["failed"] == 1
    rows = await farm.rows(outcome.content.work_id)
    assert rows["t1"].agent == agents["b"].address
    image = await farm.image(outcome)
    np.testing.assert_allclose(_strip(image, "t1"), np.broadcast_to(GREEN, (8, 4, 3)), atol=1e-5)


async def test_master__three_agents_fail_one_task__work_failed_names_it(farm):
    # every accept -> failure on a, b and c: the first task that three different agents failed
    # --> failure(work-failed naming it and them); the Blackboard marks that task failed
    scripts = {name: Script(colour=GREY, accept=(FAIL,)) for name in "abc"}
    async with farm.agents(**scripts) as agents:
        work = farm.work(tag="giveup", rules=Rules.PAPER)
        outcome = await farm.render(work)
    assert not outcome.ok and isinstance(outcome.content, WorkFailed), outcome
    task, reason = outcome.content.task_id, outcome.content.reason
    assert task in BY_COMPLEXITY and f"task {task} failed on 3 different agents" in reason
    assert all(agent.address in reason for agent in agents.values())
    assert all(task in _accepted(s) for s in scripts.values())
    assert (await farm.rows(work.work_id))[task].state is TaskState.FAILED


async def test_master__agent_joins_during_rendering__announced_and_given_tasks(farm):
    # a alone is announced the work; j registers at the DF while a renders --> the Master's DF
    # look-up finds j, announces the work to it (work-announcement), and j wins tasks
    scripts = {"a": Script(colour=RED, seconds=0.05, delay=1.5)}
    joiner = Script(colour=GREEN, seconds=0.05)
    async with farm.agents(**scripts):
        rendering = asyncio.ensure_future(farm.render(farm.work(tag="joins", rules=Rules.PAPER)))
        while not _accepted(scripts["a"]):
            await asyncio.sleep(0.05)
        async with farm.agents(j=joiner):
            outcome = await rendering
    assert outcome.ok, outcome
    assert ("work-announcement", outcome.content.work_id) in joiner.log
    assert _accepted(joiner), joiner.log
    report = await farm.report(outcome)
    assert any("joined the work" in e for e in report["events"]), report["events"]


async def test_master__rules_samples__pilot_and_tasks_compose_to_the_agents_colour(farm):
    # rules samples: announce -> a: profile-report with its pilot's sums (its colour); the
    # allocation gives each task its samples; pilot + task sums add up to the same colour
    scripts = {"a": Script(colour=BLUE)}
    async with farm.agents(**scripts):
        outcome = await farm.render(farm.work(tag="samples"))
    assert outcome.ok, outcome
    report = await farm.report(outcome)
    assert report["rules"] == "samples" and report["pilot"]["added"]
    assert report["pilot"]["tasks"] == len(TASKS)
    assert all(t["spp"] >= 1 for t in report["per_task"])
    image = await farm.image(outcome)
    np.testing.assert_allclose(image, np.broadcast_to(BLUE, image.shape), atol=1e-5)



async def test_master__agent_silent_at_announcement__left_out_after_agree_timeout(farm, monkeypatch):
    # work-announcement -> {s: (nothing), g: agree, profile-report}; after the agree timeout
    # s takes no part: no cfp reaches it, g renders every task
    monkeypatch.setattr(farm.master, "agree_timeout", 1.0)
    scripts = {"s": Script(colour=RED, announce=SILENT), "g": Script(colour=BLUE)}
    async with farm.agents(**scripts) as agents:
        outcome = await farm.render(farm.work(tag="silent", rules=Rules.PAPER))
    assert outcome.ok, outcome
    assert [p for p, _ in scripts["s"].log] == ["prepare-scene", "work-announcement"]
    assert sorted(_accepted(scripts["g"])) == sorted(BY_COMPLEXITY)
    report = await farm.report(outcome)
    assert any(e.startswith(f"{agents['s'].address} did not take part") for e in report["events"])
    assert agents["s"].address not in report["agents"]


async def test_master__same_work_requested_again__finished_tasks_come_from_the_blackboard(farm):
    # a work done, then the same work-request again --> the saved analysis and the Blackboard's
    # done rows: no announcement, no cfp; the image composed again from the stored sums
    scripts = {"a": Script(colour=RED), "b": Script(colour=GREEN, seconds=0.08)}
    async with farm.agents(**scripts):
        work = farm.work(tag="again", rules=Rules.PAPER)
        first = await farm.render(work)
        assert first.ok, first
        sent = {name: len(script.log) for name, script in scripts.items()}
        again = await farm.render(work)
    assert again.ok, again
    for name, script in scripts.items():   # only prepare-scene (best effort, before the analysis)
        assert {p for p, _ in script.log[sent[name]:]} <= {"prepare-scene"}, script.log
    report = await farm.report(again)
    assert all(t["reused"] for t in report["per_task"]) and len(report["per_task"]) == 4
    np.testing.assert_allclose(await farm.image(again), await farm.image(first), atol=1e-6)


async def test_client__stores_the_scene_renders_and_reports_progress(farm):
    # the user's RenderClient: AMS get-description, register; Repository query; PUT the scene;
    # request(work-request) with its progress line fed while the work runs
    from magarro.agents.client import RenderClient

    statuses = []
    scripts = {"a": Script(colour=GREEN, delay=0.5)}   # 2 s of rendering
    async with farm.agents(**scripts):
        async with RenderClient(farm.endpoint, ams=farm.ams) as client:
            scene = await client.store(b"the client's scene, never opened")
            work = farm.work(tag="client", rules=Rules.PAPER, scene=scene)
            outcome = await client.render(work, timeout=60, on_progress=statuses.append)
            image_png = await client.fetch(outcome.content.image_png)
    assert outcome.ok and isinstance(outcome.content, WorkResult), outcome
    assert image_png.startswith(b"\x89PNG")
    order = ["analysis", "waiting", "profiling", "rendering", "composing"]
    phases = [s.phase for s in statuses]
    assert phases and phases == sorted(phases, key=order.index), phases
    assert "rendering" in phases and all(s.total in (0, len(TASKS)) for s in statuses)


async def test_master_with_the_real_analyst__its_partition_rendered_and_composed(farm, monkeypatch):
    # the real Analyst on a packed cornell box: analyse-scene -> importance map, partition at
    # level 3 --> the scripted agent renders every task; the tasks cover the image exactly once
    import dataclasses

    from magarro.agents.analyst import AnalystAgent
    from magarro.agents.scene_package import pack_scene
    from magarro.scenes import Baseline

    jid = farm.endpoint.unique_jid("analyst")
    analyst = AnalystAgent(jid, farm.endpoint.password_for(jid), blobs=farm.blobs,
                           port=farm.endpoint.port)
    await asyncio.wait_for(analyst.start(auto_register=True), 15)
    monkeypatch.setattr(farm.master, "services",
                        dataclasses.replace(farm.master.services, analyst=analyst.address))
    from magarro.render import importance

    maps = []   # the real map, counted: a second work of the same package reuses the first's
    real_map = importance.analysis_map
    monkeypatch.setattr(importance, "analysis_map", lambda scene: maps.append(1) or real_map(scene))
    scene = await farm.blobs.upload(farm.repository_url, await asyncio.to_thread(
        pack_scene, "cornell", width=24, height=16, baseline=Baseline(spp=4, max_depth=4)))
    outcomes = []
    try:
        async with farm.agents(a=Script(colour=GREEN)):
            for tag, tasks in (("analyst", 6), ("analyst-again", 2)):
                outcomes.append(await farm.render(farm.work(
                    tag=tag, scene=scene, tasks=tasks, level=3, rules=Rules.PAPER)))
    finally:
        await analyst.stop()
    assert len(maps) == 1
    counts = []
    for outcome in outcomes:
        assert outcome.ok, outcome
        report = await farm.report(outcome)
        assert report["image"] == [24, 16] and report["tasks"] == len(report["per_task"]) > 1
        counts.append(report["tasks"])
        cover = np.zeros((16, 24), dtype=int)
        for task in report["per_task"]:
            x, y, w, h = task["rect"]
            cover[y:y + h, x:x + w] += 1
        assert (cover == 1).all()
        image = await farm.image(outcome)
        np.testing.assert_allclose(image, np.broadcast_to(GREEN, image.shape), atol=1e-5)
    assert counts[1] < counts[0]   # the second work's own partition of the same map


async def test_master__whole_image_pilot__announced_beside_the_stripes_once_image_exact(farm):
    # prepare-scene -> a, b: their stripes of the whole-image pilot, 0.5 s each; the
    # work-announcement (nothing to profile) reaches each agent while its stripes still render,
    # not after them, and only once; pilot + tasks compose to the agents' one colour
    scripts = {"a": Script(colour=GREY, pilot=(WIDTH, HEIGHT), prepare_delay=0.5),
               "b": Script(colour=GREY, pilot=(WIDTH, HEIGHT), prepare_delay=0.5)}
    async with farm.agents(**scripts):
        outcome = await farm.render(farm.work(tag="samples", spp=16))
    assert outcome.ok, outcome
    report = await farm.report(outcome)
    assert report["pilot"]["added"] and report["pilot"]["tasks"] == len(TASKS), report["pilot"]
    for name, script in scripts.items():
        said = [p for p, _ in script.log]
        assert said.count("work-announcement") == 1, script.log
        assert said.index("work-announcement") < said.index("prepare-answered"), script.log
        assert script.profiles == [()], script.profiles
        assert _accepted(script) or name == "b", script.log
    image = await farm.image(outcome)
    np.testing.assert_allclose(image, np.broadcast_to(GREY, image.shape), atol=1e-5)


async def test_master__one_agent_without_its_stripes__tasks_profiled_by_a_second_announcement(
        farm):
    # prepare-scene -> a: its stripes; b: no pilot. The whole-image pilot is left out (a
    # share is missing), so both are announced again with tasks to profile, and the work
    # composes from the per-task pilots and the tasks
    scripts = {"a": Script(colour=RED, pilot=(WIDTH, HEIGHT), prepare_delay=0.2),
               "b": Script(colour=RED)}
    async with farm.agents(**scripts):
        outcome = await farm.render(farm.work(tag="samples", spp=16))
    assert outcome.ok, outcome
    report = await farm.report(outcome)
    assert any("whole-image pilot left out" in e for e in report["events"]), report["events"]
    profiled = []
    for script in scripts.values():
        said = [p for p, _ in script.log]
        assert said.count("work-announcement") == 2, script.log
        assert len(script.profiles) == 2 and script.profiles[0] == (), script.profiles
        profiled += script.profiles[1]
    assert sorted(profiled) == sorted(t.task_id for t in TASKS)
    image = await farm.image(outcome)
    np.testing.assert_allclose(image, np.broadcast_to(RED, image.shape), atol=1e-5)


def _stripes_and_tasks(scripts, report):
    """Per pixel the colour of the agent whose pilot stripes hold it, and of the task's agent."""
    from magarro.agents.pilot_plan import pilot_stripes

    stripe_colour = np.zeros((HEIGHT, WIDTH, 3))
    for script in scripts.values():
        for r in pilot_stripes(script.prepares[0][0], 2, WIDTH, HEIGHT):
            stripe_colour[r.y:r.y + r.height, r.x:r.x + r.width] = script.colour
    task_colour = np.zeros((HEIGHT, WIDTH, 3))
    for task in report["per_task"]:
        x, y, w, h = task["rect"]
        task_colour[y:y + h, x:x + w] = _colour_of(task["agent"].split("@")[0], scripts)
    return stripe_colour, task_colour


async def test_master__pilot_continuation__both_agents_render_it_and_it_weighs_as_the_pilot(farm):
    # prepare-scene -> a, b: stripes at 2 spp; at once a second prepare-scene (pilot-pass 1):
    # 2 spp more of the same stripes. The image adds them to the pilot: a pixel of agent i's
    # stripes in a task rendered by agent j is (4 c_i + 32 c_j) / 36 (the pilot 2 + 2 samples
    # of weight 1, the task the baseline's 32 per unit area); dropped or counted twice, 2 or 6
    scripts = {"a": Script(colour=RED, pilot=(WIDTH, HEIGHT), prepare_delay=0.2, delay=0.1),
               "b": Script(colour=BLUE, pilot=(WIDTH, HEIGHT), prepare_delay=0.2, delay=0.1)}
    async with farm.agents(**scripts):
        outcome = await farm.render(farm.work(tag="samples", spp=32))
    assert outcome.ok, outcome
    report = await farm.report(outcome)
    assert report["pilot"]["spp"] == 4 and report["pilot"]["added"], report["pilot"]
    assert not any("continuation left out" in e for e in report["events"]), report["events"]
    for script in scripts.values():
        assert [p for _, p in script.prepares] == [0, 1], script.prepares
    stripe_colour, task_colour = _stripes_and_tasks(scripts, report)
    image = await farm.image(outcome)
    np.testing.assert_allclose(image, (4 * stripe_colour + 32 * task_colour) / 36, atol=1e-5)


async def test_master__one_agent_refuses_the_continuation__none_added_pilot_weighs_its_own(farm):
    # prepare-scene pass 1 -> a: its 2 spp; b: refuse. Only one stripe set would have the
    # extra samples (an uneven density): neither is added, the pilot is its 2 spp,
    # (2 c_i + 32 c_j) / 34, and the report says why
    scripts = {"a": Script(colour=RED, pilot=(WIDTH, HEIGHT), prepare_delay=0.1, delay=0.1),
               "b": Script(colour=BLUE, pilot=(WIDTH, HEIGHT), prepare_delay=0.1, delay=0.1,
                           continuation=REFUSE)}
    async with farm.agents(**scripts):
        outcome = await farm.render(farm.work(tag="samples", spp=32))
    assert outcome.ok, outcome
    report = await farm.report(outcome)
    assert report["pilot"]["spp"] == 2, report["pilot"]
    assert any("continuation left out" in e for e in report["events"]), report["events"]
    stripe_colour, task_colour = _stripes_and_tasks(scripts, report)
    image = await farm.image(outcome)
    np.testing.assert_allclose(image, (2 * stripe_colour + 32 * task_colour) / 34, atol=1e-5)
