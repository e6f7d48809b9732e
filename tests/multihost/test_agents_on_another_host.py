"""Issue 14 item 5: render agents on another host, for real, across two network namespaces.

    farm host (netns)  magarro serve --bind 10.A.B.1 --agents 0
         | veth pair, nothing else
    agents host (netns)  2 x magarro agent --xmpp 10.A.B.1:PORT --token-file F --ca-file C
                         magarro render hetero --xmpp 10.A.B.1:PORT ...

Twice: with `--bind 10.A.B.1` (the address is the JID domain and the certificate's IP name), and
with `--bind 0.0.0.0 --advertise farm-X.test`, a host name both namespaces resolve (their
/etc/hosts), which is then the JID domain and the certificate's DNS name.

The agents host has its own loopback: the farm's XMPP server, AMS and Repository are reachable
from it only at the veth address, so the work completes only if every address the farm hands out
(JID domain, certificate name, Repository URL) names that address. Each host keeps its own trace
file (as separate machines would); all of them together check clean.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.live_trace import live_farm_violations

import veth_pair  # beside this file (pytest puts the folder on the path)

pytestmark = pytest.mark.slow

START_TIMEOUT_S = 120.0   # a cold machine compiles kernels and benchmarks the agents once
RENDER_TIMEOUT_S = 240.0


@pytest.fixture
def veth():
    reason = veth_pair.available()
    if reason:
        pytest.skip(reason)
    with veth_pair.VethPair() as pair:
        yield pair


def magarro(*args: str) -> list[str]:
    return [sys.executable, "-m", "magarro.agents.cli", *args]


def start(veth, side: str, argv: list[str], log: Path, **kwargs):
    """`argv` in namespace `side`, its output to `log` (a pipe nobody reads would fill and
    stall it): (process, log)."""
    with open(log, "w") as out:
        return veth.popen(side, argv, stdout=out, stderr=subprocess.STDOUT, **kwargs), log


def line_of(started, prefix: str) -> str:
    """The first line of a started process's log that starts with `prefix`, once written."""
    process, log = started
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:
        for line in log.read_text().splitlines():
            if line.startswith(prefix):
                return line
        if process.poll() is not None:
            break
        time.sleep(0.2)
    raise AssertionError(f"no {prefix!r} line within {START_TIMEOUT_S:g} s (exit "
                         f"{process.poll()}):\n{log.read_text()}")


def field(line: str, name: str) -> str:
    return line.split(f"{name}=")[1].split()[0]


@pytest.mark.parametrize("named_by", ["address", "host-name"])
def test_agents_on_another_host__work_completes_over_the_veth_and_traces_check_clean(
        veth, tmp_path, named_by):
    host = veth.farm_ip if named_by == "address" else veth.farm_name
    # the second also on the fixed ports a firewall would open (free: the namespace is new)
    listen = ["--bind", veth.farm_ip] if named_by == "address" else \
        ["--bind", "0.0.0.0", "--advertise", host, "--port", "5222", "--repository-port", "8080"]
    farm_dir, agents_dir = tmp_path / "farm-host", tmp_path / "agents-host"
    farm_dir.mkdir(), agents_dir.mkdir()
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    env.pop("MAGARRO_TRACE", None)
    up = line_of(start(veth, "farm", magarro("serve", *listen, "--state",
                                             str(farm_dir / "state")),
                       farm_dir / "serve.log", cwd=farm_dir, env=env), "farm up:")
    xmpp, trace = field(up, "xmpp"), Path(field(up, "trace"))
    assert xmpp.startswith(f"{host}:") and field(up, "ams") == f"ams@{host}"
    assert field(up, "repository").startswith(f"http://{host}:")
    if named_by == "host-name":
        assert (xmpp, field(up, "repository")) == (f"{host}:5222", f"http://{host}:8080")
    # kept with the secrets: a restart with the same --state keeps what agents trust
    assert Path(field(up, "certificate")) == farm_dir / "state" / "tls" / f"{host}_cert.pem"
    # What an operator copies to the other machine: the token file and the certificate
    token, certificate = agents_dir / "join-token", agents_dir / "farm-cert.pem"
    token.write_text(Path(field(up, "token-file")).read_text())
    token.chmod(0o600)
    certificate.write_text(Path(field(up, "certificate")).read_text())

    port = xmpp.split(":")[1]
    unreachable = veth.run("agents", [sys.executable, "-c", "import socket; socket."
                                      f"create_connection(('127.0.0.1', {port}), timeout=2)"],
                           timeout=10)
    assert unreachable.returncode != 0  # the agents host's loopback is its own

    names = [f"render-{side}-{veth.links['farm'][3:]}" for side in ("a", "b")]
    agents, agent_envs = [], []
    for name in names:
        agent_env = {**env, "MAGARRO_TRACE": str(agents_dir / f"{name}.trace.jsonl")}
        agent_envs.append(agent_env)
        agents.append(start(veth, "agents", magarro(
            "agent", "--xmpp", xmpp, "--token-file", str(token), "--ca-file", str(certificate),
            "--name", name, "--threads", "1"), agents_dir / f"{name}.log",
            cwd=agents_dir, env=agent_env))
    for agent, name in zip(agents, names):
        assert f"{name}@{host}" in line_of(agent, "render agent")

    out = agents_dir / "hetero.png"
    client_env = {**env, "MAGARRO_TRACE": str(agents_dir / "client.trace.jsonl")}
    render = veth.run("agents", magarro(
        "render", "hetero", "-o", str(out), "--xmpp", xmpp, "--token-file", str(token),
        "--ca-file", str(certificate), "--width", "48", "--height", "36", "--spp", "8",
        "--max-depth", "4", "--tasks", "4", "--opt", "N", "--no-reference"),
        cwd=agents_dir, env=client_env, timeout=RENDER_TIMEOUT_S)
    assert render.returncode == 0, render.stdout + render.stderr
    report = json.loads(out.with_suffix(".json").read_text())
    assert sorted(int(t["task"]) for t in report["per_task"]) == list(range(report["tasks"]))
    remote = {f"{name}@{host}" for name in names}
    assert set(report["agents"]) <= remote and {t["agent"] for t in report["per_task"]} <= remote
    assert report["uncovered_pixels"] == 0

    # The Repository the agents were sent to is at the veth address, and only there
    farm_trace = trace.read_text()
    assert f"http://{host}:" in farm_trace and "127.0.0.1" not in farm_trace
    merged = tmp_path / "all-hosts.trace.jsonl"
    merged.write_text(farm_trace + "".join(Path(e["MAGARRO_TRACE"]).read_text()
                                           for e in (*agent_envs, client_env)))
    check = subprocess.run(magarro("trace", "check", str(merged)), capture_output=True,
                           text=True, timeout=60)
    # The farm still runs: its Master's DF subscription is open
    assert live_farm_violations(check.stdout) == [] and check.stderr == "", check.stdout + check.stderr
