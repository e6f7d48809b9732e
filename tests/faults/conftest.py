"""Fixtures of the fault tests: a small tmpfs the test mounts itself (disk full, read-only).
Helpers (filling a disk, the process tree of a command) are in fault_helpers.py.

Issue 11's faults, one file each (the bad inputs, items 17 and 18, are in tests/bad_input/):
6 lost XMPP server: test_process_faults.py (render --xmpp, serve), test_agent_reconnect.py;
7 silent DF registrant: test_df_liveness.py, test_master_faults.py (agree timeout);
8 --state lock and poisoned work ids: test_state_and_imports.py, test_master_faults.py;
9 `import mitsuba` race: test_state_and_imports.py; 10 SIGKILL orphans and 12 exit codes:
test_process_faults.py; 11 disk full: test_disk_full.py, test_master_faults.py; 13 recovered
agents: test_master_faults.py; 14 floods: test_flood.py; 15 unrouted messages:
test_unrouted.py; 16 trace rotation: test_trace_rotation.py."""

from __future__ import annotations

import subprocess
import uuid
from pathlib import Path

import pytest


def _mount(target: Path, options: str) -> None:
    target.mkdir(parents=True, exist_ok=True)
    run = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(target)],
                         capture_output=True, text=True)
    if run.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here (needs root): {run.stderr.strip()}")


@pytest.fixture
def small_disk(tmp_path):
    """`make(size="256k", read_only=False) -> Path`: a tmpfs of that size, unmounted after."""
    mounted = []

    def make(size: str = "256k", read_only: bool = False) -> Path:
        target = tmp_path / f"disk-{uuid.uuid4().hex[:6]}"
        _mount(target, f"size={size}" + (",ro" if read_only else ""))
        mounted.append(target)
        return target

    yield make
    for target in mounted:
        subprocess.run(["umount", "-l", str(target)], capture_output=True)
