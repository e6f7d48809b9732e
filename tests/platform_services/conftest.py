"""The platform (AMS and DF, `magarro up`) in its own OS process on each test server, and
helpers to start and SIGKILL other agent processes. Every process gets a new session and is
stopped by process group. The platform's join token is read from the owner-only file that
`magarro up` names (`token-file=`); agents made here are admitted with it unless asked not to."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import uuid
from dataclasses import dataclass
from pathlib import Path

import pytest

from magarro.platform.agent import FipaAgent

HERE = Path(__file__).parent
HEARTBEAT_TIMEOUT = 1.5  # the platform process's: an agent silent this long is gone (the
# conformance tests repeat it: test modules do not import conftest)


class Process:
    """A child in its own process group, with its stdout read line by line."""

    def __init__(self, command: list[str], **kwargs):
        self.popen = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                      stdin=subprocess.DEVNULL, text=True,
                                      start_new_session=True, **kwargs)

    def wait_for_line(self, prefix: str, timeout: float = 20.0) -> str:
        import selectors
        import time

        deadline = time.monotonic() + timeout
        with selectors.DefaultSelector() as selector:
            selector.register(self.popen.stdout, selectors.EVENT_READ)
            while time.monotonic() < deadline:
                if not selector.select(timeout=max(deadline - time.monotonic(), 0)):
                    break
                line = self.popen.stdout.readline()
                if not line:
                    break
                if line.startswith(prefix):
                    return line.strip()
        self.kill()
        raise AssertionError(f"no line {prefix!r} from {self.popen.args[:4]}; stderr: "
                             f"{self.popen.stderr.read()[-1500:]}")

    def send(self, sig: int) -> None:
        os.killpg(self.popen.pid, sig)

    def kill(self, sig: int = signal.SIGKILL) -> None:
        try:
            os.killpg(self.popen.pid, sig)
        except ProcessLookupError:
            pass
        try:
            self.popen.wait(5)
        except subprocess.TimeoutExpired:
            os.killpg(self.popen.pid, signal.SIGKILL)
            self.popen.wait(5)


@dataclass(frozen=True)
class RunningPlatform:
    endpoint: object
    ams: str
    df: str
    process: Process
    token: str = ""
    certificate: str = ""   # the embedded server's TLS certificate ("external" on Prosody)


def up_fields(line: str) -> dict[str, str]:
    """`platform up: a=1 b=2` -> {"a": "1", "b": "2"}."""
    return dict(part.split("=", 1) for part in line.split()[2:] if "=" in part)


@pytest.fixture(scope="session")
def platform(xmpp, tmp_path_factory):
    """`magarro up --xmpp` against the session's server, in its own process."""
    tag = uuid.uuid4().hex[:8]
    process = Process([sys.executable, "-m", "magarro.agents.cli", "up",
                       "--xmpp", f"{xmpp.domain}:{xmpp.port}", "--ams-name", f"ams-{tag}",
                       "--df-name", f"df-{tag}", "--heartbeat-timeout", str(HEARTBEAT_TIMEOUT),
                       "--runs", str(tmp_path_factory.mktemp("runs"))])
    fields = up_fields(process.wait_for_line("platform up:"))
    token = Path(fields["token-file"]).read_text().strip()
    yield RunningPlatform(xmpp, xmpp.jid(f"ams-{tag}"), xmpp.jid(f"df-{tag}"), process, token,
                          fields["certificate"])
    process.kill(signal.SIGTERM)


@pytest.fixture
def start_member(platform):
    """Starts an agent process that joins the platform; returns (jid, Process)."""
    started = []

    def start(*, lease: float = 30.0, type: str = "render") -> tuple[str, Process]:
        jid = platform.endpoint.unique_jid("member")
        process = Process([sys.executable, str(HERE / "member_process.py"), "--port",
                           str(platform.endpoint.port), "--jid", jid, "--ams", platform.ams,
                           "--lease", str(lease), "--type", type],
                          env={**os.environ, "MAGARRO_JOIN_TOKEN": platform.token})
        started.append(process)
        process.wait_for_line("joined")
        return jid, process

    yield start
    for process in started:
        process.kill()


@pytest.fixture
async def client(platform):
    """A FipaAgent in the test process (another OS process than the AMS and DF), admitted (joined
    with the token, heartbeat 0.5 s) unless `admitted=False`."""
    from magarro.platform.membership import join

    agents = []

    async def make(prefix: str = "client", *, admitted: bool = True) -> FipaAgent:
        jid = platform.endpoint.unique_jid(prefix)
        agent = FipaAgent(jid, platform.endpoint.password_for(jid), port=platform.endpoint.port)
        await agent.start(auto_register=True)
        agents.append(agent)
        if admitted:
            await join(agent, platform.ams, token=platform.token, heartbeat=0.5)
        return agent

    yield make
    for agent in agents:
        await agent.stop()
