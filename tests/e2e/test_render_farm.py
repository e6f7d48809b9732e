"""MAgarRO end to end: the render workflow over real XMPP, with render agents in their own OS
processes (issue 5). Small images and few samples; each test is seconds to a minute."""

from __future__ import annotations

import asyncio
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import msgspec
import pytest

from magarro.agents.commands import work_id_of
from magarro.ontology.blackboard import ONTOLOGY_NAME as BLACKBOARD, BbQuery, BbRows, TaskState
from magarro.ontology.rendering import Level, WorkRequest, WorkResult

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[2]


def magarro(*args, cwd, timeout=300):
    return subprocess.run([sys.executable, "-m", "magarro.agents.cli", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=timeout)


def test_render__two_agent_processes_on_embedded_server__image_report_and_clean_trace(tmp_path):
    # magarro render cornell --agents 2 -> PNG, EXR, JSON, TXT, trace; trace check passes
    out = tmp_path / "cornell.png"
    run = magarro("render", "cornell", "-o", str(out), "--agents", "2", "--width", "32",
                  "--height", "32", "--spp", "8", "--max-depth", "4", "--tasks", "4",
                  "--opt", "N", "--reference-spp", "32", "--cache-dir", str(tmp_path / "cache"),
                  cwd=tmp_path)
    assert run.returncode == 0, run.stdout + run.stderr
    for suffix in (".png", ".exr", ".json", ".txt", ".trace.jsonl"):
        assert out.with_suffix(suffix).is_file(), suffix
    report = json.loads(out.with_suffix(".json").read_text())
    assert len(report["agents"]) == 2
    assert sorted(int(t["task"]) for t in report["per_task"]) == list(range(report["tasks"]))
    assert report["error"]["relmse"] >= 0 and report["uncovered_pixels"] == 0
    check = magarro("trace", "check", str(out.with_suffix(".trace.jsonl")), cwd=tmp_path)
    assert check.returncode == 0, check.stdout + check.stderr


async def _assigned_row(farm, work_id):
    while True:
        outcome = await farm.client.query(farm.jids["blackboard"], BbQuery(id_work=work_id),
                                          ontology=BLACKBOARD, timeout=5.0)
        if outcome.ok and isinstance(outcome.content, BbRows):
            for row in outcome.content.rows:
                if row.state is TaskState.ASSIGNED:
                    return row
        await asyncio.sleep(0.1)


async def _work(farm, scene, *, tasks, spp, opt="VS", width=48, height=36):
    from magarro.agents.scene_package import pack_scene
    from magarro.scenes import Baseline

    ref = await farm.store(pack_scene(scene, width=width, height=height,
                                      baseline=Baseline(spp=spp, max_depth=4)))
    return WorkRequest(work_id=f"w-{os.urandom(6).hex()}", scene=ref, scene_name=scene, level=3,
                       tasks=tasks, optimisation=Level(opt))


async def _report(farm, outcome) -> dict:
    assert outcome.ok and isinstance(outcome.content, WorkResult), outcome
    return json.loads(await farm.fetch(outcome.content.report))


async def test_render__agent_sigkilled_mid_task__task_rendered_elsewhere_credit_drops(tmp_path):
    # a: accept task t, SIGKILL -> the AMS marks a gone, the DF drops it -> t re-auctioned to b
    from magarro.agents.farm import RenderFarm

    async with RenderFarm(agents=2, threads=2, runs_root=tmp_path) as farm:
        work = await _work(farm, "hetero", tasks=4, spp=256)
        rendering = asyncio.ensure_future(farm.render(work, timeout=240))
        row = await asyncio.wait_for(_assigned_row(farm, work.work_id), 120)
        victim = next(p for jid, p in farm.agent_processes() if jid == row.agent)
        os.killpg(victim.pid, signal.SIGKILL)
        report = await _report(farm, await asyncio.wait_for(rendering, 240))
    tasks = {t["task"]: t for t in report["per_task"]}
    assert len(tasks) == report["tasks"] == len(report["per_task"])   # none lost, none twice
    assert tasks[row.id_task]["agent"] != row.agent
    assert tasks[row.id_task]["attempts"] >= 2
    assert report["credits"][row.agent]["credit"] < 0
    assert report["uncovered_pixels"] == 0 and not report["rejected_tiles"]


async def test_render__farm_stopped_mid_work_and_restarted__finished_tasks_not_rendered_again(
        tmp_path):
    # run 1: stop once a task is done; run 2 (same state, same work): done tasks reused
    from magarro.agents.farm import RenderFarm

    state = tmp_path / "state"
    async with RenderFarm(agents=2, threads=2, runs_root=tmp_path, state_dir=state) as farm:
        work = await _work(farm, "hetero", tasks=6, spp=128)
        rendering = asyncio.ensure_future(farm.render(work, timeout=240))
        while True:
            outcome = await farm.client.query(farm.jids["blackboard"],
                                              BbQuery(id_work=work.work_id), ontology=BLACKBOARD)
            done = [r.id_task for r in outcome.content.rows if r.state is TaskState.DONE]
            if done or rendering.done():
                break
            await asyncio.sleep(0.05)
        rendering.cancel()
    assert done, "no task finished before the first run ended"
    async with RenderFarm(agents=2, threads=2, runs_root=tmp_path, state_dir=state) as farm:
        again = await _work(farm, "hetero", tasks=6, spp=128)   # the scene stored anew
        work = msgspec.structs.replace(work, scene=again.scene)
        report = await _report(farm, await farm.render(work, timeout=240))
    reused = {t["task"] for t in report["per_task"] if t["reused"]}
    assert set(done) <= reused
    assert len(report["per_task"]) == report["tasks"]


@pytest.mark.prosody
def test_render__agents_in_processes_against_prosody__image_written(tmp_path, prosody_xmpp):
    out = tmp_path / "p.png"
    run = magarro("render", "cornell", "-o", str(out), "--agents", "2", "--width", "24",
                  "--height", "24", "--spp", "4", "--max-depth", "3", "--tasks", "3",
                  "--no-reference", "--xmpp", f"{prosody_xmpp.domain}:{prosody_xmpp.port}",
                  cwd=tmp_path)
    assert run.returncode == 0, run.stdout + run.stderr
    report = json.loads(out.with_suffix(".json").read_text())
    assert len(report["agents"]) == 2 and report["uncovered_pixels"] == 0


def test_work_id__same_scene_and_settings__same_id():
    class Args:
        level, tasks, opt, spp, max_depth, variant = 3, 16, "N", 64, 8, None
    assert work_id_of("ab" * 32, Args) == work_id_of("ab" * 32, Args)
    Args.opt = "VB"
    assert work_id_of("ab" * 32, Args) != work_id_of("cd" * 32, Args)


def test_render__opt_vs__matches_single_process_mitsuba_within_noise(tmp_path):
    # --opt VS keeps the scene's settings: relMSE vs a 512-spp reference within 1.1x of a
    # plain Mitsuba render's (median of three seeds) at the same samples and depth
    import numpy as np

    from magarro.render.metrics import relmse
    from magarro.render.scene import load_scene
    from magarro.scenes import Baseline

    scene = load_scene("cornell", width=48, height=48, baseline=Baseline(spp=16, max_depth=8))
    reference = scene.render(spp=512, max_depth=8, seed=99)
    np.save(tmp_path / "ref.npy", reference)
    plain = sorted(relmse(reference, scene.render(spp=16, max_depth=8, seed=s)) for s in (1, 2, 3))
    out = tmp_path / "vs.png"
    run = magarro("render", "cornell", "-o", str(out), "--agents", "2", "--width", "48",
                  "--height", "48", "--spp", "16", "--max-depth", "8", "--tasks", "6",
                  "--opt", "VS", "--reference", str(tmp_path / "ref.npy"), cwd=tmp_path)
    assert run.returncode == 0, run.stdout + run.stderr
    report = json.loads(out.with_suffix(".json").read_text())
    assert all(t["spp"] == 16 and t["max_depth"] == 8 for t in report["per_task"])
    assert report["error"]["relmse"] <= 1.1 * plain[1], (report["error"], plain)
