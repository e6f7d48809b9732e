"""Issue 11, item 11: a full disk is a clear error that stops the work, not a retry loop, and
leaves nothing truncated; a read-only output folder is refused before anything starts. Each
test mounts its own small tmpfs (root) and removes it."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

from magarro.agents.blackboard_store import BlackboardError, BlackboardStore
from magarro.agents.output_files import OutputError, write_files
from magarro.ontology.blackboard import BbErrorReason, BbTask

from fault_helpers import fill


def _tasks(n: int):
    return [BbTask(id_task=f"t{i}", size=64, complexity=0.5) for i in range(n)]


def test_blackboard__disk_full__one_clear_error_and_the_table_unchanged(small_disk):
    disk = small_disk("256k")
    store = BlackboardStore(disk / "blackboard.sqlite3")
    store.create_work("w-kept", _tasks(4))
    fill(disk)
    with pytest.raises(BlackboardError) as error:
        for i in range(200):     # one of these needs a new page: the disk has none
            store.create_work(f"w-{i}", _tasks(64))
    assert error.value.reason is BbErrorReason.INTERNAL_ERROR
    assert error.value.detail.startswith("disk full: the Blackboard cannot write")
    assert len(store.rows("w-kept")) == 4           # what was stored stays readable
    assert store.rows(f"w-{i}") == ()               # the refused write left nothing half done
    store.close()


def test_output_files__disk_full__named_error_and_no_truncated_file(small_disk, tmp_path):
    disk = small_disk("128k")
    png, exr = disk / "o.png", disk / "o.exr"
    exr.write_bytes(b"the earlier image")
    with pytest.raises(OutputError, match=r"cannot write .*o\.exr: No space left on device"):
        write_files({png: b"p" * 20_000, exr: b"e" * 400_000})
    assert not png.exists()                          # both or neither: no lone PNG
    assert exr.read_bytes() == b"the earlier image"  # the earlier file is untouched
    assert sorted(p.name for p in disk.iterdir()) == ["o.exr"]   # no .part left behind


def test_render__read_only_output_folder__refused_up_front(small_disk, tmp_path):
    disk = small_disk("64k", read_only=True)
    started = time.monotonic()
    run = subprocess.run([sys.executable, "-m", "magarro.agents.cli", "render", "hetero",
                          "-o", str(disk / "out.png")], cwd=tmp_path, capture_output=True,
                         text=True, timeout=30)
    assert run.returncode == 2 and time.monotonic() - started < 5
    assert f"-o {disk / 'out.png'}: cannot write in {disk} (Read-only file system)" in run.stderr
    assert not (tmp_path / "runs").exists()
