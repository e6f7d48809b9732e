"""`magarro up` and `magarro demo` as a user runs them: clean stop, one-line errors, a trace."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import time

import pytest

from magarro.platform.launcher import PlatformError, parse_xmpp_address
from magarro.platform.xmpp_server import accepts_connections

MAGARRO = [sys.executable, "-m", "magarro.agents.cli"]


def _run(args, timeout=30):
    return subprocess.run([*MAGARRO, *args], capture_output=True, text=True, timeout=timeout,
                          start_new_session=True)


def _last_line(text: str) -> str:
    return text.strip().splitlines()[-1]


@pytest.mark.parametrize("text, expected", [
    ("localhost", ("localhost", 5222)), ("xmpp.example:5223", ("xmpp.example", 5223))])
def test_parse_xmpp_address__host_and_port(text, expected):
    assert parse_xmpp_address(text) == expected


@pytest.mark.parametrize("text", [":5222", "host:port", "host:70000"])
def test_parse_xmpp_address__malformed__platform_error(text):
    with pytest.raises(PlatformError):
        parse_xmpp_address(text)


@pytest.mark.slow
def test_up__sigterm__everything_stopped_within_seconds(tmp_path):
    process = subprocess.Popen([*MAGARRO, "up", "--runs", str(tmp_path)], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        line = process.stdout.readline()
        assert line.startswith("platform up:"), process.stderr.read()
        port = int(line.split("xmpp=localhost:")[1].split()[0])
        assert accepts_connections("127.0.0.1", port)
        started = time.monotonic()
        process.send_signal(signal.SIGTERM)
        assert process.wait(10) == 128 + signal.SIGTERM   # 143, with a line saying so
        assert "stopped by SIGTERM" in process.stderr.read()
        assert time.monotonic() - started < 5
        assert not accepts_connections("127.0.0.1", port)
        assert list(tmp_path.glob("run-*/trace.jsonl")) or list(tmp_path.glob("run-*"))
    finally:
        if process.poll() is None:
            process.kill()


@pytest.mark.slow
def test_up__port_in_use__one_line_error_exit_2(tmp_path):
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen()
        port = sock.getsockname()[1]
        result = _run(["up", "--port", str(port), "--runs", str(tmp_path)])
    assert result.returncode == 2
    assert f"port {port}" in _last_line(result.stderr) and "in use" in result.stderr


@pytest.mark.slow
def test_up__xmpp_server_that_does_not_answer__one_line_error_exit_2(tmp_path):
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    result = _run(["up", "--xmpp", f"localhost:{port}", "--runs", str(tmp_path)])
    assert result.returncode == 2
    assert "does not answer" in _last_line(result.stderr)


@pytest.mark.slow
def test_up__wrong_password_on_existing_server__one_line_error_exit_2(embedded_xmpp, tmp_path):
    name = embedded_xmpp.unique_jid("ams").split("@")[0]
    base = ["up", "--xmpp", f"{embedded_xmpp.domain}:{embedded_xmpp.port}", "--ams-name", name,
            "--df-name", f"df-{name}", "--runs", str(tmp_path)]
    first = subprocess.Popen([*MAGARRO, *base, "--password", "right"], stdout=subprocess.PIPE,
                             stderr=subprocess.DEVNULL, text=True, start_new_session=True)
    try:
        assert first.stdout.readline().startswith("platform up:")
    finally:
        first.send_signal(signal.SIGTERM)
        first.wait(10)
    result = _run([*base, "--password", "wrong"])
    assert result.returncode == 2
    assert "wrong password" in _last_line(result.stderr)


@pytest.mark.slow
def test_demo__runs_contract_net_across_processes__exit_0_and_trace_written(tmp_path):
    result = _run(["demo", "--runs", str(tmp_path)], timeout=60)
    assert result.returncode == 0, result.stderr[-2000:]
    [trace] = tmp_path.glob("run-*/trace.jsonl")
    assert str(trace) in result.stdout
    records = [json.loads(line) for line in trace.read_text().splitlines() if line.strip()]
    performatives = {r["performative"] for r in records if r.get("protocol") ==
                     "fipa-contract-net"}
    assert {"cfp", "propose", "accept-proposal", "inform"} <= performatives
    agents = {r["agent"] for r in records if r.get("event") == "recv"}
    assert any(a.startswith("provider-") for a in agents)  # recorded in the provider process
