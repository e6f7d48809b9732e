"""Issue 11, items 8 (one process owns a `--state` folder at a time) and 9 (the first two works
of a fresh farm no longer race on `import mitsuba`)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from magarro.agents.farm import RenderFarm
from magarro.agents.state_lock import StateLock, StateLocked
from magarro.platform.launcher import PlatformError

HOLD = textwrap.dedent("""
    import sys, time
    from magarro.agents.state_lock import StateLock
    StateLock(sys.argv[1]).acquire()
    print("locked", flush=True)
    time.sleep(60)
""")


def test_state_lock__second_owner__refused_naming_the_first_and_freed_by_its_death(tmp_path):
    state = tmp_path / "state"
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(state)], stdout=subprocess.PIPE,
                              text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(StateLocked, match=rf"{state} is in use by pid {holder.pid} "):
            StateLock(state).acquire()
    finally:
        holder.send_signal(signal.SIGKILL)   # no clean-up at all: the kernel drops the lock
        holder.wait(5)
    with StateLock(state) as lock:
        assert f"pid {os.getpid()}" in lock.path.read_text()


async def test_farm__state_in_use__refused_at_once_before_the_platform_starts(tmp_path):
    state = tmp_path / "state"
    with StateLock(state):
        started = time.monotonic()
        with pytest.raises(PlatformError, match="is in use by pid"):
            async with RenderFarm(agents=0, state_dir=state, runs_root=tmp_path / "runs"):
                pass
        assert time.monotonic() - started < 2
    assert not (tmp_path / "runs").exists()    # nothing was started


RACE = textwrap.dedent("""
    import threading
    from magarro.render.scene import load_scene
    errors = []
    def load():
        try:
            load_scene("cornell", width=8, height=8)
        except Exception as error:
            errors.append(repr(error))
    threads = [threading.Thread(target=load) for _ in range(2)]
    [t.start() for t in threads]
    [t.join() for t in threads]
    print(errors)
""")


@pytest.mark.slow
def test_first_two_scene_loads_of_a_fresh_process__no_import_race():
    # two worker threads load the first scenes of a fresh interpreter at once (the Analyst's
    # first two works): one used to get "module 'mitsuba' has no attribute 'variant'"
    run = subprocess.run([sys.executable, "-c", RACE], capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 0, run.stderr[-2000:]
    assert run.stdout.strip() == "[]"
