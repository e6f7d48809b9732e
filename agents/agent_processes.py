"""Render agent processes on this machine (`magarro agent`), started and stopped as a group.

Each process runs in its own session (process group), so stopping it stops whatever it forked,
and gets SIGTERM from the kernel when this process ends, even by SIGKILL
(`magarro.platform.parent_death`); its output goes to `<folder>/<name>.log`. The CPU threads are
split between the processes.
Secrets travel in the environment, which only the same user can read (/proc/PID/environ), not
on the command line, which anyone can (`ps`): the farm's join token (`MAGARRO_JOIN_TOKEN`) and a
new random XMPP password per agent (`MAGARRO_XMPP_PASSWORD`).
"""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from magarro.agents.process_exits import wait_exit
from magarro.platform.admission import TOKEN_ENV
from magarro.platform.parent_death import die_with_parent
from magarro.platform.xmpp_server import XmppEndpoint

PASSWORD_ENV = "MAGARRO_XMPP_PASSWORD"


@dataclass
class AgentProcesses:
    endpoint: XmppEndpoint
    ams: str
    log_folder: Path
    token: str | None = None
    rules: Path | None = None
    variant: str | None = None
    processes: list[tuple[str, subprocess.Popen]] = field(default_factory=list)

    def start(self, count: int, *, threads: int | None = None, tags: tuple[str, ...] = ()) -> None:
        total = threads or os.cpu_count() or 1
        share = max(1, total // count) if count else 1
        for i in range(count):
            name = f"render-{len(self.processes) + 1}-{uuid.uuid4().hex[:6]}"
            jid = self.endpoint.jid(name)
            command = [sys.executable, "-m", "magarro.agents.cli", "agent",
                       "--xmpp", f"{self.endpoint.domain}:{self.endpoint.port}",
                       "--ams", self.ams, "--name", name, "--threads", str(share)]
            if self.endpoint.certificate is not None:  # public: verify the server with it
                command += ["--ca-file", str(self.endpoint.certificate)]
            env = {**os.environ, PASSWORD_ENV: XmppEndpoint.password_for(jid)}
            if self.token:
                env[TOKEN_ENV] = self.token
            if self.rules:
                command += ["--rules", str(self.rules)]
            if self.variant:
                command += ["--variant", self.variant]
            for tag in tags:
                command += ["--tag", tag]
            self.log_folder.mkdir(parents=True, exist_ok=True)
            with open(self.log_folder / f"{name}.log", "wb") as log:
                process = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT,
                                           start_new_session=True, env=env,
                                           preexec_fn=die_with_parent())
            self.processes.append((jid, process))

    async def stop(self, grace: float = 5.0) -> None:
        """SIGTERM to every group, SIGKILL to what is still there after `grace` seconds."""
        for _, process in self.processes:
            _signal_group(process, signal.SIGTERM)
        deadline = time.monotonic() + grace
        for _, process in self.processes:  # woken by each exit (pidfd), not a 50 ms poll
            if not await wait_exit(process, max(0.0, deadline - time.monotonic())):
                _signal_group(process, signal.SIGKILL)
                await asyncio.to_thread(process.wait, 5)
        self.processes.clear()


def _signal_group(process: subprocess.Popen, sig: int) -> None:
    try:
        os.killpg(process.pid, sig)
    except (ProcessLookupError, PermissionError):
        pass
