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

from magarro.agents.work_settings import work_id_of
from magarro.ontology.blackboard import TaskState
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
    for task in report["per_task"]:   # what the report promises per task
        assert {"agent", "C", "Nd", "S", "Rl", "Ls", "Ibs", "t_est", "t_real", "left_out"} <= set(task)
    assert "time:" in out.with_suffix(".txt").read_text()
    check = magarro("trace", "check", str(out.with_suffix(".trace.jsonl")), cwd=tmp_path)
    assert check.returncode == 0, check.stdout + check.stderr
    # docs/architecture.md's sequence diagram draws the kinds of message this render sent
    sys.path.insert(0, str(ROOT / "docs"))
    import make_sequence_diagram as diagram
    drawn = diagram.parse(diagram.in_document(diagram.DOC.read_text()))
    fresh = diagram.arrows(diagram.read(out.with_suffix(".trace.jsonl")))
    assert diagram.compare(drawn, fresh) == ([], []), \
        "(not sent, not drawn): redraw with docs/make_sequence_diagram.py"


async def _assigned_row(client, work_id):
    while True:
        for row in await client.tasks(work_id):
            if row.state is TaskState.ASSIGNED:
                return row
        await asyncio.sleep(0.1)


async def _work(client, scene, *, tasks, spp, opt="VS", width=48, height=36):
    from magarro.agents.scene_package import pack_scene
    from magarro.scenes import Baseline

    ref = await client.store(pack_scene(scene, width=width, height=height,
                                      baseline=Baseline(spp=spp, max_depth=4)))
    return WorkRequest(work_id=f"w-{os.urandom(6).hex()}", scene=ref, scene_name=scene, level=3,
                       tasks=tasks, optimisation=Level(opt))


async def _report(client, outcome) -> dict:
    assert outcome.ok and isinstance(outcome.content, WorkResult), outcome
    return json.loads(await client.fetch(outcome.content.report))


async def test_render__agent_sigkilled_mid_task__task_rendered_elsewhere_credit_drops(tmp_path):
    # a: accept task t, SIGKILL -> the AMS marks a gone, the DF drops it -> t re-auctioned to b
    from magarro.agents.farm import RenderFarm

    async with RenderFarm(agents=2, threads=2, runs_root=tmp_path) as farm, \
            farm.client() as client:
        work = await _work(client, "hetero", tasks=4, spp=256)
        rendering = asyncio.ensure_future(client.render(work, timeout=240))
        row = await asyncio.wait_for(_assigned_row(client, work.work_id), 120)
        victim = next(p for jid, p in farm.agent_processes() if jid == row.agent)
        os.killpg(victim.pid, signal.SIGKILL)
        report = await _report(client, await asyncio.wait_for(rendering, 240))
    tasks = {t["task"]: t for t in report["per_task"]}
    assert len(tasks) == report["tasks"] == len(report["per_task"])   # none lost, none twice
    assert tasks[row.id_task]["agent"] != row.agent
    assert tasks[row.id_task]["attempts"] >= 2
    assert report["credits"][row.agent]["credit"] < 0
    assert report["uncovered_pixels"] == 0 and not report["rejected_tiles"]


async def test_render__agent_sigkilled_while_profiling__work_finishes_on_the_other(tmp_path):
    # announce -> {a: SIGKILL before its profile report, b: profile report} -> all tasks on b
    from magarro.agents.farm import RenderFarm

    async with RenderFarm(agents=2, threads=2, runs_root=tmp_path) as farm, \
            farm.client() as client:
        work = await _work(client, "hetero", tasks=4, spp=64)
        (victim_jid, victim), (survivor, _) = farm.agent_processes()
        rendering = asyncio.ensure_future(client.render(work, timeout=240))
        await asyncio.sleep(0.3)
        os.killpg(victim.pid, signal.SIGKILL)
        report = await _report(client, await asyncio.wait_for(rendering, 240))
    assert {t["agent"] for t in report["per_task"]} == {survivor}
    assert len(report["per_task"]) == report["tasks"] and report["uncovered_pixels"] == 0


async def test_render__farm_stopped_mid_work_and_restarted__finished_tasks_not_rendered_again(
        tmp_path):
    # run 1: stop once a task is done; run 2 (same state, same work): done tasks reused
    from magarro.agents.farm import RenderFarm

    state = tmp_path / "state"
    async with RenderFarm(agents=2, threads=2, runs_root=tmp_path, state_dir=state) as farm, \
            farm.client() as client:
        work = await _work(client, "hetero", tasks=6, spp=128)
        rendering = asyncio.ensure_future(client.render(work, timeout=240))
        while True:
            done = [r.id_task for r in await client.tasks(work.work_id)
                    if r.state is TaskState.DONE]
            if done or rendering.done():
                break
            await asyncio.sleep(0.05)
        rendering.cancel()
    assert done, "no task finished before the first run ended"
    async with RenderFarm(agents=2, threads=2, runs_root=tmp_path, state_dir=state) as farm, \
            farm.client() as client:
        again = await _work(client, "hetero", tasks=6, spp=128)   # the scene stored anew
        work = msgspec.structs.replace(work, scene=again.scene)
        report = await _report(client, await client.render(work, timeout=240))
    reused = {t["task"] for t in report["per_task"] if t["reused"]}
    assert set(done) <= reused
    assert len(report["per_task"]) == report["tasks"]


@pytest.mark.prosody
def test_render__served_farm_on_prosody__render_joins_it_with_agents_in_processes(
        tmp_path, prosody_xmpp):
    # magarro serve --xmpp prosody --agents 2 (its own process); magarro render --xmpp joins
    address = f"{prosody_xmpp.domain}:{prosody_xmpp.port}"
    serve = subprocess.Popen([sys.executable, "-m", "magarro.agents.cli", "serve", "--xmpp",
                              address, "--agents", "2", "--threads", "2"], cwd=tmp_path,
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                             start_new_session=True)
    try:
        line = serve.stdout.readline()
        assert line.startswith("farm up:"), line + serve.stdout.read()
        ams = line.split("ams=")[1].split()[0]
        token_file = line.split("token-file=")[1].split()[0]  # owner-only, as serve printed
        out = tmp_path / "p.png"
        run = magarro("render", "cornell", "-o", str(out), "--width", "24", "--height", "24",
                      "--spp", "4", "--max-depth", "3", "--tasks", "3", "--no-reference",
                      "--xmpp", address, "--ams", ams, "--token-file", token_file, cwd=tmp_path)
        assert run.returncode == 0, run.stdout + run.stderr
        report = json.loads(out.with_suffix(".json").read_text())
        assert len(report["agents"]) == 2 and report["uncovered_pixels"] == 0
    finally:
        os.killpg(serve.pid, signal.SIGTERM)
        serve.wait(timeout=30)


def test_render__xmpp_with_no_platform_there__clear_error(tmp_path, embedded_xmpp):
    # nothing serves on this server: the render says so in one line, exit 1 or 2
    run = magarro("render", "cornell", "-o", str(tmp_path / "n.png"), "--no-reference",
                  "--xmpp", f"{embedded_xmpp.domain}:{embedded_xmpp.port}",
                  "--ams", embedded_xmpp.unique_jid("nobody"), cwd=tmp_path, timeout=120)
    assert run.returncode != 0
    assert "no MAgarRO platform answers" in run.stderr, run.stderr


def test_work_id__same_scene_and_settings__same_id():
    class Args:
        level, tasks, opt, spp, max_depth, variant = 3, 16, "N", 64, 8, None
    assert work_id_of("ab" * 32, Args) == work_id_of("ab" * 32, Args)
    Args.opt = "VB"
    assert work_id_of("ab" * 32, Args) != work_id_of("cd" * 32, Args)


def test_render__paper_rules_opt_vs__matches_single_process_mitsuba_within_noise(tmp_path):
    # --rules paper --opt VS keeps the scene's settings: relMSE vs a 512-spp reference within
    # 1.1x of a plain Mitsuba render's (median of three seeds) at the same samples and depth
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
                  "--opt", "VS", "--reference", str(tmp_path / "ref.npy"), "--baseline-run",
                  "--rules", "paper", cwd=tmp_path)
    assert run.returncode == 0, run.stdout + run.stderr
    report = json.loads(out.with_suffix(".json").read_text())
    assert all(t["spp"] == 16 and t["max_depth"] == 8 for t in report["per_task"])
    assert report["error"]["relmse"] <= 1.1 * plain[1], (report["error"], plain)
    unoptimised = report["unoptimised"]   # the same comparison, made by the command itself
    assert unoptimised["seconds"] > 0 and unoptimised["spp"] == 16
    assert report["error"]["relmse"] <= 1.1 * unoptimised["relmse"] or \
        report["error"]["relmse"] <= 1.1 * plain[2]


def test_render__samples_rules_time_budget__unbiased_sums_within_budget_error_estimated(tmp_path):
    # --time 12 (rules samples, the default): the Master allocates the samples from the pilots;
    # every task at the scene's depth, composed from sums (no band), the report's estimated
    # relMSE near the measured one, the work within its budget (load on this machine: +25%)
    import numpy as np

    from magarro.render.scene import load_scene
    from magarro.scenes import Baseline

    scene = load_scene("cornell", width=48, height=48, baseline=Baseline(spp=16, max_depth=8))
    np.save(tmp_path / "ref.npy", scene.render(spp=1024, max_depth=8, seed=99))
    out = tmp_path / "t.png"
    run = magarro("render", "cornell", "-o", str(out), "--agents", "2", "--width", "48",
                  "--height", "48", "--spp", "16", "--max-depth", "8", "--tasks", "6",
                  "--time", "12", "--reference", str(tmp_path / "ref.npy"), cwd=tmp_path)
    assert run.returncode == 0, run.stdout + run.stderr
    report = json.loads(out.with_suffix(".json").read_text())
    assert report["rules"] == "samples" and report["biased"] == [] and report["composition"] == "sums"
    assert all(t["max_depth"] == 8 and t["band"] == 0 for t in report["per_task"])
    assert report["pilot"]["added"] and report["pilot"]["spp"] >= 2
    # the pilot was rendered beside the analysis, a band of rows per agent, and costs every task
    assert report["pilot"]["tasks"] == report["tasks"]
    breakdown = report["timeline"]["breakdown"]
    assert len(breakdown) == 2 and all(b["pilot_render"] > 0 and b["render"] > 0
                                       for b in breakdown.values())
    assert report["total_seconds"] <= 12 * 1.25, report["phases_seconds"]
    assert max(report["kernels"].values()) <= 2
    measured, estimated = report["error"]["relmse"], report["estimated_relmse"]
    assert measured / 2.5 < estimated < measured * 2.5, (estimated, measured)
    assert "estimated relMSE" in out.with_suffix(".txt").read_text()
