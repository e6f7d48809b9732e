"""End to end (issue 14, first "Must show"): `magarro serve` with two agents; three works
submitted at once with different priorities, one a frame range of three frames of a `$frame`
scene; the high-priority work finishes first, the middle one is cancelled mid-work and ends
cancelled with its agents free again, every frame file and report is written, and
`magarro trace check` finds the trace clean. Small images and few samples: seconds per frame."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.live_trace import live_farm_violations

DATA = Path(__file__).parent / "data"


def magarro(*args, cwd, timeout=120, **kwargs):
    return subprocess.run([sys.executable, "-m", "magarro.agents.cli", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=timeout, **kwargs)


class Served:
    """`magarro serve --agents 2 --threads 2 --state STATE`, which can be stopped and started
    again on the same state folder (a new XMPP port, the same join token and queue)."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.process: subprocess.Popen | None = None
        self.platform: list[str] = []
        self.trace: Path | None = None

    def start(self) -> None:
        # Its output goes to a file: a pipe nobody reads once the farm is up would fill and
        # stall the farm.
        log = self.folder / f"serve-{time.monotonic_ns()}.log"
        with log.open("w") as out:
            self.process = subprocess.Popen(
                [sys.executable, "-m", "magarro.agents.cli", "serve", "--agents", "2",
                 "--threads", "2", "--state", str(self.folder / "state")], cwd=self.folder,
                stdout=out, stderr=subprocess.STDOUT, text=True, start_new_session=True)
        deadline = time.monotonic() + 120
        while True:
            up = [line for line in log.read_text().splitlines() if line.startswith("farm up:")]
            if up:
                line = up[0]
                break
            assert self.process.poll() is None and time.monotonic() < deadline, log.read_text()
            time.sleep(0.2)
        self.platform = ["--xmpp", line.split("xmpp=")[1].split()[0],
                         "--ams", line.split("ams=")[1].split()[0],
                         "--token-file", line.split("token-file=")[1].split()[0],
                         "--ca-file", line.split("certificate=")[1].split()[0]]
        self.trace = Path(line.split("trace=")[1].split()[0])

    def stop(self) -> None:
        if self.process is None:
            return
        os.killpg(self.process.pid, signal.SIGTERM)
        try:
            self.process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(self.process.pid, signal.SIGKILL)
            self.process.wait()
        self.process = None


@pytest.fixture(scope="module")
def farm(tmp_path_factory):
    served = Served(tmp_path_factory.mktemp("queue-farm"))
    served.start()
    try:
        yield served
    finally:
        served.stop()


def _wait_for(platform, until: str, timeout: float, then_cancel: str | tuple = ()) -> dict:
    """The queue-status once `until` (a Python expression over `works` by id and `agents`)
    holds, read by a client in its own process (queue_probe.py), which cancels `then_cancel`
    (a work id, or several) at once when given (no process start between what was seen and
    the cancel)."""
    cancels = (then_cancel,) if isinstance(then_cancel, str) else then_cancel
    run = subprocess.run(
        [sys.executable, str(Path(__file__).parent / "queue_probe.py"), *platform,
         "--until", until, "--timeout", str(timeout),
         *(arg for work_id in cancels for arg in ("--cancel", work_id))],
        capture_output=True, text=True, timeout=timeout + 60)
    assert run.returncode == 0, run.stdout + run.stderr
    return json.loads(run.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_three_works_at_once__priority_first__one_cancelled__frames_written__trace_clean(farm):
    folder, platform, trace = farm.folder, farm.platform, farm.trace
    submits = {
        "high": ["hetero", "--width", "32", "--height", "24", "--spp", "4", "--tasks", "4",
                 "--priority", "10"],
        # heavy enough (the scene's own samples: --opt VS) to be seen rendering and cancelled
        "mid": ["cornell", "--width", "128", "--height", "96", "--spp", "4096", "--opt", "VS",
                "--tasks", "24", "--priority", "5"],
        "frames": [str(DATA / "moving_sphere.xml"), "--frames", "1-3", "--tasks", "4",
                   "--priority", "0"],
    }
    ids = {}
    # high and mid at once; then the frames, paused at once: submitted with the others, the
    # frame range could be finished (it is small) before a pause reached the Master
    for batch in (("high", "mid"), ("frames",)):
        processes = {name: subprocess.Popen(
            [sys.executable, "-m", "magarro.agents.cli", "submit", *submits[name], *platform],
            cwd=folder, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            for name in batch}
        for name, process in processes.items():
            out, err = process.communicate(timeout=120)
            assert process.returncode == 0, err
            ids[name] = out.strip().splitlines()[-1]
            assert ids[name].startswith("w-"), out

    # The frame range is held back (paused) while the others run.
    paused = magarro("pause", ids["frames"], *platform, cwd=folder)
    assert paused.returncode == 0 and "paused" in paused.stdout, paused.stderr

    # The middle work is cancelled once it renders: some of its tasks done, not all.
    mid = f"works[{ids['mid']!r}]"
    status = _wait_for(platform, f"{mid}['state'] in ('running', 'done') and 0 < "
                       f"{mid}.get('tasks_done', 0)", timeout=240, then_cancel=ids["mid"])
    assert {w["work_id"]: w for w in status["works"]}[ids["mid"]]["state"] == "running"
    again = magarro("cancel", ids["mid"], *platform, cwd=folder)
    assert again.returncode == 1 and "cannot cancel a work that is cancelled" in again.stderr

    # Its agents are free again: with the high-priority work done and the frames paused, both
    # agents are idle and none is working for the cancelled work.
    status = _wait_for(platform, f"works[{ids['high']!r}]['state'] == 'done' and "
                       f"works[{ids['frames']!r}]['state'] == 'paused' and len(agents) == 2 "
                       "and all(a.get('state', 'idle') == 'idle' for a in agents)", timeout=120)
    assert all(a.get("work_id", "") != ids["mid"] for a in status["agents"]), status["agents"]
    resumed = magarro("resume", ids["frames"], *platform, cwd=folder)
    assert resumed.returncode == 0, resumed.stderr

    watch = magarro("status", "--watch", *platform, cwd=folder, timeout=300)
    assert watch.returncode == 0, watch.stderr
    status = _wait_for(platform, "True", timeout=10)
    works = {w["work_id"]: w for w in status["works"]}
    assert works[ids["mid"]]["state"] == "cancelled"
    assert "cancelled" in watch.stdout and "done" in watch.stdout
    assert works[ids["high"]]["state"] == "done" and works[ids["frames"]]["state"] == "done"
    assert works[ids["high"]]["finished_at"] < works[ids["frames"]]["finished_at"]

    outputs = folder / "state" / "outputs"
    for frame in (1, 2, 3):
        for suffix in (".exr", ".png", ".json"):
            assert (outputs / ids["frames"] / f"out_{frame:04d}{suffix}").stat().st_size > 0
        report = json.loads((outputs / ids["frames"] / f"out_{frame:04d}.json").read_text())
        assert report["frame"] == frame and report["queue_work_id"] == ids["frames"]
    frames = works[ids["frames"]]["frames"]
    assert [f["frame"] for f in frames] == [1, 2, 3]
    assert all(f["state"] == "done" and f["output_png"]["sha256"] for f in frames)
    # the frames differ: the sphere moved
    pngs = [(outputs / ids["frames"] / f"out_{f:04d}.png").read_bytes() for f in (1, 2, 3)]
    assert len(set(pngs)) == 3
    assert (outputs / ids["high"] / "out.png").is_file()
    assert not (outputs / ids["mid"] / "out.png").exists()

    check = magarro("trace", "check", str(trace), cwd=folder)
    assert live_farm_violations(check.stdout) == [] and check.stderr == "", check.stdout + check.stderr

    # A restarted serve resumes its queue: a work queued just before the stop completes after
    # it, and the finished ones keep their states.
    late = magarro("submit", str(DATA / "moving_sphere.xml"), "--frames", "4-5", "--tasks", "2",
                   *platform, cwd=folder)
    assert late.returncode == 0, late.stderr
    late_id = late.stdout.strip().splitlines()[-1]
    farm.stop()
    farm.start()
    status = _wait_for(farm.platform, f"works[{late_id!r}]['state'] == 'done'", timeout=120)
    works = {w["work_id"]: w for w in status["works"]}
    assert [works[ids[n]]["state"] for n in ("high", "mid", "frames")] == [
        "done", "cancelled", "done"]
    assert (outputs / late_id / "out_0005.png").is_file()


@pytest.mark.slow
def test_submit_and_detached_render__require_tag_no_agent_has__queued_waiting_saying_why(farm):
    # `magarro submit --require-tag gpu` and `magarro render --xmpp ... --detach --require-tag
    # gpu` on a farm whose two agents advertise no tag: both queued, the Master offers their
    # tasks to nobody and the queue says why (the requirement travelled with the request; a
    # detached render used to drop it); then both cancelled (the probe checks each answer)
    small = ["--width", "16", "--height", "16", "--spp", "4", "--tasks", "2",
             "--require-tag", "gpu", *farm.platform]
    commands = (["submit", "cornell", *small],
                ["render", "hetero", "-o", "unused.png", "--detach", *small])
    processes = [subprocess.Popen([sys.executable, "-m", "magarro.agents.cli", *command],
                                  cwd=farm.folder, stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True) for command in commands]
    ids = []
    for process in processes:
        out, err = process.communicate(timeout=120)
        assert process.returncode == 0, err
        ids.append(out.strip().splitlines()[-1])
    waiting = " and ".join(f"works[{i!r}].get('waiting_for') == 'no agent with tag gpu'"
                           for i in ids)
    status = _wait_for(farm.platform, waiting, timeout=120, then_cancel=tuple(ids))
    works = {w["work_id"]: w for w in status["works"]}
    assert all(works[i].get("tasks_done", 0) == 0 for i in ids)    # nobody rendered them
    assert not any(a.get("work_id", "") in ids for a in status["agents"])
