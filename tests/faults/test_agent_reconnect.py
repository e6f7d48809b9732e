"""Issue 11, item 6 (agents' side): a render agent whose XMPP server went away connects and
joins again with back-off once the server and the platform are back, instead of exiting for
good (before: "after a Prosody restart the farm came back with no agents")."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import uuid

import pytest

from magarro.agents.commands.agent import backoff_delays
from magarro.platform.xmpp_server import EmbeddedServer, free_port

from fault_helpers import wait_for_line

MAGARRO = [sys.executable, "-m", "magarro.agents.cli"]


def test_backoff_delays__double_up_to_30_s_within_the_budget():
    assert list(backoff_delays(100)) == [1, 2, 4, 8, 16, 30, 30]
    assert list(backoff_delays(0)) == []


def _up(port: int, tag: str, runs, state) -> subprocess.Popen:
    # the same --state both times: the same secrets, so the agent's join token stays valid
    process = subprocess.Popen(
        [*MAGARRO, "up", "--xmpp", f"localhost:{port}", "--ams-name", f"ams-{tag}",
         "--df-name", f"df-{tag}", "--runs", str(runs), "--state", str(state)],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL, text=True, start_new_session=True)
    wait_for_line(process, "platform up:", timeout=30)
    return process


def _stop(process: subprocess.Popen) -> None:
    try:
        os.killpg(process.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    process.wait(5)


@pytest.mark.slow
def test_agent__server_restarted__connects_and_joins_again(tmp_path):
    port, tag = free_port(), uuid.uuid4().hex[:6]
    server = EmbeddedServer(tmp_path / "server-1", port=port)
    server.start()
    state = tmp_path / "state"
    platform = _up(port, tag, tmp_path / "runs", state)
    agent = subprocess.Popen(
        [*MAGARRO, "agent", "--xmpp", f"localhost:{port}", "--ams", f"ams-{tag}@localhost",
         "--name", f"render-{tag}", "--threads", "1", "--reconnect", "60",
         "--token-file", str(state / "join-token")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        wait_for_line(agent, "render agent ", timeout=120)
        server.stop()                       # the server goes away, and the platform with it
        _stop(platform)
        server = EmbeddedServer(tmp_path / "server-2", port=port)
        server.start()
        time.sleep(3)   # the agent's first tries find the server without a platform yet
        platform = _up(port, tag, tmp_path / "runs", state)
        assert "up: V_cp" in wait_for_line(agent, "render agent ", timeout=60)   # joined again
        assert agent.poll() is None
    finally:
        _stop(agent)
        _stop(platform)
        server.stop()
