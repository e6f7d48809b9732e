"""Issue 11, items 6 (a lost XMPP server is noticed in seconds by every process), 10 (a
SIGKILLed `magarro render` leaves no process behind) and 12 (SIGINT and SIGTERM exit 130 and
143 with a message). Real commands in their own sessions; the process tree is read from /proc."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fault_helpers import alive, descendants, wait_for_line
from magarro.platform.xmpp_server import free_port

MAGARRO = [sys.executable, "-m", "magarro.agents.cli"]
SMALL = ["--width", "64", "--height", "48", "--spp", "1024", "--tasks", "4", "--no-reference"]


def _start(args, cwd) -> subprocess.Popen:
    return subprocess.Popen([*MAGARRO, *args], cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True,
                            start_new_session=True)


def _gone_within(pids, seconds: float) -> set[int]:
    deadline = time.monotonic() + seconds
    while alive(pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    return alive(pids)


def _cleanup(*processes):
    for process in processes:
        for pid in descendants(process.pid) | {process.pid}:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        process.wait(5)


@pytest.mark.slow
def test_render__sigkill__its_server_and_agents_end_too(tmp_path):
    # render (its own farm: XMPP server, agents) --SIGKILL--> nothing it started runs on
    render = _start(["render", "hetero", "-o", "out.png", "--agents", "1", *SMALL], tmp_path)
    try:
        wait_for_line(render, "work ")
        children = descendants(render.pid)
        assert len(children) >= 2                   # the XMPP server, the render agent
        render.send_signal(signal.SIGKILL)
        render.wait(5)
        assert _gone_within(children, 10) == set()
    finally:
        _cleanup(render)


@pytest.mark.slow
def test_served_farm__client_sigterm_then_server_death__each_noticed_in_seconds(tmp_path):
    serve = _start(["serve", "--agents", "0", "--state", "state"], tmp_path)
    renders = []
    try:
        up = wait_for_line(serve, "farm up:")
        address = re.search(r"xmpp=(\S+)", up).group(1)
        run_dir = Path(re.search(r"run=(\S+)", up).group(1))
        join = ["--xmpp", address, "--token-file", re.search(r"token-file=(\S+)", up).group(1)]
        # 1. a client is stopped: exit 143 and a line saying why, at once
        renders.append(_start(["render", "hetero", "-o", "a.png", *join, *SMALL], tmp_path))
        wait_for_line(renders[-1], "work ")
        renders[-1].send_signal(signal.SIGTERM)
        assert renders[-1].wait(10) == 128 + signal.SIGTERM
        assert "magarro render: stopped by SIGTERM" in renders[-1].stderr.read()
        # 2. the XMPP server dies while a work waits (no agent yet): the client fails at once
        # with the reason, and `serve` exits non-zero instead of staying up with nothing
        renders.append(_start(["render", "hetero", "-o", "b.png", *join, *SMALL], tmp_path))
        wait_for_line(renders[-1], "work ")
        server = int((run_dir / "pyjabber.ready").read_text())
        killed = time.monotonic()
        os.killpg(server, signal.SIGKILL)
        assert renders[-1].wait(15) == 2
        assert "was lost while waiting for the work" in renders[-1].stderr.read()
        assert serve.wait(15) == 3
        assert time.monotonic() - killed < 15
        assert "magarro serve: the embedded XMPP server exited" in serve.stderr.read()
    finally:
        _cleanup(serve, *renders)


def test_render__xmpp_server_not_there__clear_error_in_seconds(tmp_path):
    # Once it turns to the server ("starting agents"), it says nothing answers after its
    # CONNECT_TIMEOUT_S wait. Timed from that line, not from the process's start: Python,
    # Mitsuba and the scene before it took 6.3 s at load 7.4 (and the platform's imports,
    # then done before the wait, 12 s more: 19.9 s against the 10 s this test allowed)
    from magarro.agents.server_answers import CONNECT_TIMEOUT_S

    port = free_port()
    render = subprocess.Popen([*MAGARRO, "render", "hetero", "-o", "o.png", "--xmpp",
                               f"localhost:{port}", *SMALL], cwd=tmp_path, text=True,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    seen = {}
    for line in render.stderr:
        seen.setdefault(line.split("  ")[0].strip(), (time.monotonic(), line))
    assert render.wait(30) == 2
    said = next(key for key in seen if key.startswith("magarro render: "))
    assert said == f"magarro render: no XMPP server answers at localhost:{port} (waited 3 s)"
    assert seen[said][0] - seen["starting agents"][0] < CONNECT_TIMEOUT_S + 1.0, seen


def test_up__sigint__exit_130_with_a_message(tmp_path):
    up = _start(["up", "--runs", "runs"], tmp_path)
    try:
        wait_for_line(up, "platform up:", timeout=30)
        children = descendants(up.pid)
        up.send_signal(signal.SIGINT)
        assert up.wait(10) == 128 + signal.SIGINT
        assert "magarro: stopped by SIGINT" in up.stderr.read()
        assert _gone_within(children, 5) == set()
    finally:
        _cleanup(up)


def test_up__its_xmpp_server_dies__exit_3_in_seconds(tmp_path):
    up = _start(["up", "--runs", "runs"], tmp_path)
    try:
        line = wait_for_line(up, "platform up:", timeout=30)
        run_dir = Path(re.search(r"run=(\S+)", line).group(1))
        os.killpg(int((run_dir / "pyjabber.ready").read_text()), signal.SIGKILL)
        assert up.wait(10) == 3
        assert "magarro up: the embedded XMPP server exited" in up.stderr.read()
    finally:
        _cleanup(up)
