"""Stopping a process a test started in its own session (`start_new_session=True`)."""

from __future__ import annotations

import os
import signal
import subprocess


def stop_group(process: subprocess.Popen, *, timeout: float = 30.0) -> None:
    """SIGTERM to the process's whole group (a farm's agents and server with it), SIGKILL if it
    has not exited within `timeout` s: a test never leaves a farm running behind it."""
    os.killpg(process.pid, signal.SIGTERM)
    try:
        process.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait(timeout=timeout)
