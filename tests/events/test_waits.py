"""Waits that end on events: a child's exit (pidfd), the farm's wait for its agents (DF
notifications and exits), and the Master's next deadline (agents/master_wake.py)."""

from __future__ import annotations

import asyncio
import subprocess
import sys
import time
from types import SimpleNamespace

import pytest
from event_helpers import until

from magarro.agents.farm import PlatformError, RenderFarm
from magarro.agents.master_composition import PreviewClock
from magarro.agents.master_wake import MIN_WAKE_S, WakeGroup, run_wake, seconds_to_wake
from magarro.agents.process_exits import ExitWatch, wait_exit
from magarro.agents.render_directory import RenderDirectory
from magarro.agents.work_progress import WorkProgress
from magarro.ontology.agent_management import (
    AGENT_MANAGEMENT, DfAgentDescription, Register, ServiceDescription,
)
from magarro.platform.agent import FipaAgent
from magarro.platform.df import DfAgent


def _sleeper(seconds: float) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", f"import time; time.sleep({seconds})"])


async def test_exit_watch__child_exits__first_set_at_once_with_its_status():
    quick = subprocess.Popen([sys.executable, "-c", "import sys, time; time.sleep(0.3); "
                                                    "sys.exit(3)"])
    slow = _sleeper(30)
    try:
        with ExitWatch([("slow", slow), ("quick", quick)]) as watch:
            name, process = await asyncio.wait_for(asyncio.shield(watch.first), 10)
            assert (name, process.returncode) == ("quick", 3) and slow.returncode is None
        assert slow.poll() is None      # leaving the watch did not wait for the slow one
    finally:
        slow.kill()
        slow.wait()


async def test_wait_exit__running_then_killed__false_then_true():
    process = _sleeper(30)
    assert not await wait_exit(process, 0.2)
    process.terminate()
    started = time.monotonic()
    assert await wait_exit(process, 10) and time.monotonic() - started < 1.0


def _fake_farm(processes, run_dir):
    return SimpleNamespace(render_agents=SimpleNamespace(processes=processes),
                           info=SimpleNamespace(run_dir=run_dir))


async def _master_like(started, df):
    """A Master's directory of render agents; `master.looked` counts the wait's looks at it
    (one at the start, one per wake: a wait woken by events only looks once per event)."""
    master = await started(FipaAgent, "master")
    directory = RenderDirectory(master, df.address)
    directory.start()
    master.directory = directory
    master.looked = 0

    async def render_agents():
        master.looked += 1
        return sorted(await directory.render_agents())
    master.render_agents = render_agents
    await until(lambda: directory.live, 5, "the directory subscribed")
    return master


async def test_farm_wait_for_agents__agent_registers__returns_on_the_notification(
        started, tmp_path):
    df = await started(DfAgent, "df-farm")
    master = await _master_like(started, df)
    agent = await started(FipaAgent, "render")
    process = _sleeper(30)
    try:
        waiting = asyncio.ensure_future(RenderFarm._wait_for_agents(
            _fake_farm([(agent.address, process)], tmp_path), master, 1))
        await asyncio.sleep(0.3)
        assert not waiting.done() and master.looked <= 1   # asleep, not polling
        entry = DfAgentDescription(name=agent.address,
                                   services=(ServiceDescription(type="render"),))
        assert (await agent.request(df.address, Register(description=entry),
                                    ontology=AGENT_MANAGEMENT.name, timeout=10)).ok
        await asyncio.wait_for(waiting, 5)
        assert master.looked == 2     # woken once, by the DF's notification
    finally:
        process.kill()
        process.wait()
        await master.directory.close()


async def test_farm_wait_for_agents__agent_process_exits__error_at_once_naming_its_log(
        started, tmp_path):
    df = await started(DfAgent, "df-exit")
    master = await _master_like(started, df)
    process = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(0.3); exit(2)"])
    try:
        with pytest.raises(PlatformError, match=r"render-x@h exited with status 2 .*render-x\.log"):
            await asyncio.wait_for(RenderFarm._wait_for_agents(
                _fake_farm([("render-x@h", process)], tmp_path), master, 1), 10)
        # woken once, by the exit (its pidfd), or the exit seen at the first look: a poll would
        # look again and again while the child starts and sleeps (0.67 s under load, once over
        # the 0.6 s this said)
        assert master.looked <= 2
    finally:
        await master.directory.close()


def test_seconds_to_wake__earliest_timed_event__none_when_nothing_is_timed():
    assert seconds_to_wake(now_wall=100.0, now_mono=5.0) is None
    assert seconds_to_wake(assignment_deadlines=[130.0, 110.0], isolated_until={"a": 140.0},
                           resting_until=[6.5], now_wall=100.0, now_mono=5.0) == 1.5
    assert seconds_to_wake(preview_due=5.25, patience_until=70.0, now_wall=100.0,
                           now_mono=5.0) == 0.25
    assert seconds_to_wake(assignment_deadlines=[99.0], now_wall=100.0, now_mono=0) == MIN_WAKE_S


def test_run_wake__idle_run__no_timer_at_all():
    # a run with nothing assigned, nobody resting and no preview pending sleeps until an event
    progress = WorkProgress({"0": 0.5})
    run = SimpleNamespace(progress=progress, resting={}, preview_clock=PreviewClock())
    assert run_wake(run, isolated={}, previews=True, patience_until=None) is None
    progress.award("0", "a@h", 2.0, now=time.time())
    wake = run_wake(run, isolated={}, previews=True, patience_until=None)
    assert wake is not None and wake > 30     # the assignment's deadline, not a tick
    run.preview_clock.tile_arrived()
    assert run_wake(run, isolated={}, previews=True, patience_until=None) == MIN_WAKE_S
    assert run_wake(run, isolated={}, previews=False, patience_until=None) > 30
    past = time.monotonic() - 1.0             # a patience already over is not a busy wait
    assert run_wake(run, isolated={}, previews=False, patience_until=past) > 30


async def test_wake_group__one_run_changes__every_run_wakes():
    group = WakeGroup()
    a, b = group.event(), group.event()
    a.set()
    assert a.is_set() and b.is_set()
    b.clear()
    assert a.is_set() and not b.is_set()
