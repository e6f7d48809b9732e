"""Helpers of the fault tests (imported by name; conftest.py holds the fixtures)."""

from __future__ import annotations

import os
import selectors
import subprocess
import time
from pathlib import Path


def fill(folder: Path) -> None:
    """Fills the file system of `folder` to the last byte."""
    try:
        with open(folder / "filler", "wb") as handle:
            while True:
                handle.write(b"\0" * 4096)
                handle.flush()
    except OSError:
        pass


def descendants(pid: int) -> set[int]:
    """Every live process below `pid` (children, theirs, ...), from /proc."""
    parents: dict[int, int] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            parents[int(entry)] = int(stat.rsplit(")", 1)[1].split()[1])
    found, frontier = set(), {pid}
    while frontier:
        frontier = {child for child, parent in parents.items() if parent in frontier} - found
        found |= frontier
    return found


def alive(pids) -> set[int]:
    """Those of `pids` still running (zombies count as gone)."""
    left = set()
    for pid in pids:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state != "Z":
            left.add(pid)
    return left


def wait_for_line(process: subprocess.Popen, prefix: str, timeout: float = 120.0) -> str:
    """The first stdout line of `process` starting with `prefix`; kills it and fails if none
    comes within `timeout` seconds."""
    deadline = time.monotonic() + timeout
    with selectors.DefaultSelector() as selector:
        selector.register(process.stdout, selectors.EVENT_READ)
        while time.monotonic() < deadline:
            if not selector.select(timeout=max(0.0, deadline - time.monotonic())):
                break
            line = process.stdout.readline()
            if not line:
                break
            if line.startswith(prefix):
                return line.strip()
    process.kill()
    stderr = process.stderr.read()[-2000:] if process.stderr else ""
    raise AssertionError(f"no {prefix!r} line from {process.args[:4]}; stderr: {stderr}")
