"""A render farm on this machine: the platform, the MAgarRO services and render agent processes.

    async with RenderFarm(agents=2) as farm:
        result = await farm.render(work_request, on_progress=print)

`RenderFarm` starts the FIPA platform (`magarro.platform.launcher.Platform`: embedded XMPP
server on loopback, AMS, DF), then in this process the Model Repository, Blackboard, Analyst
and Master agents (named in the AMS's platform description, so render agents find them from the
AMS's address alone), and `agents` render agent processes (`magarro agent`), each with its
share of the CPU threads. With `xmpp=HOST[:PORT]` it uses an existing server and whatever render
agents are connected to it, and starts `agents` more (0 by default).

On leaving, agent processes get SIGTERM, then SIGKILL, by process group; then the services and
the platform stop.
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

import aiohttp

from magarro.agents.analyst import AnalystAgent
from magarro.agents.blackboard import BlackboardAgent
from magarro.agents.blob_store import BlobClient
from magarro.agents.master import MasterAgent, Services
from magarro.agents.repository import RepositoryAgent
from magarro.ontology.agent_management import ApService
from magarro.ontology.blackboard import ONTOLOGY_NAME as BLACKBOARD, BbQuery, BbRows, TaskState
from magarro.ontology.rendering import ONTOLOGY_NAME as RENDERING, WorkRequest
from magarro.platform.agent import FipaAgent
from magarro.platform.launcher import Platform, PlatformError, parse_xmpp_address, start_agent
from magarro.platform.xmpp_server import DEFAULT_DOMAIN, XmppEndpoint

AGENT_START_TIMEOUT_S = 120.0


@dataclass
class RenderFarm:
    agents: int = 2
    threads: int | None = None          # CPU threads in all (default: all cores)
    xmpp: str | None = None
    password: str | None = None
    runs_root: Path | str = "runs"
    run_dir: Path | None = None
    state_dir: Path | None = None       # Blackboard, Repository and Master state (kept across runs)
    rules: Path | None = None
    variant: str | None = None
    live_view: bool = False             # serve the live trace viewer on a loopback port
    live: object = field(default=None, init=False)
    platform: Platform | None = field(default=None, init=False)
    info: object = field(default=None, init=False)
    services: list = field(default_factory=list, init=False)
    processes: list = field(default_factory=list, init=False)
    session: aiohttp.ClientSession | None = field(default=None, init=False)
    client: FipaAgent | None = field(default=None, init=False)
    blobs: BlobClient | None = field(default=None, init=False)
    repository: RepositoryAgent | None = field(default=None, init=False)

    async def __aenter__(self) -> RenderFarm:
        try:
            await self._start()
        except BaseException:
            await self._stop()
            raise
        return self

    async def __aexit__(self, *exc) -> None:
        await self._stop()

    # -- start and stop -------------------------------------------------------------------------

    async def _start(self) -> None:
        domain = parse_xmpp_address(self.xmpp)[0] if self.xmpp else DEFAULT_DOMAIN
        jids = {kind: f"{kind}-{uuid.uuid4().hex[:8]}@{domain}" for kind in
                ("blackboard", "repository", "analyst", "master")}
        # The AMS names these services in its platform description (ap-description), so a
        # render agent given only the AMS's address finds them.
        self.platform = Platform(
            xmpp=self.xmpp, password=self.password, runs_root=self.runs_root, run_dir=self.run_dir,
            extra_services=tuple(ApService(name=kind, type=kind, addresses=(jid,))
                                 for kind, jid in jids.items()))
        self.info = await self.platform.__aenter__()
        endpoint: XmppEndpoint = self.info.endpoint
        if self.live_view:
            from magarro.platform.trace_live import serve_live
            self.live = await serve_live(self.info.trace_path, title="MAgarRO render")
        state = Path(self.state_dir or self.info.run_dir / "state")
        state.mkdir(parents=True, exist_ok=True)
        self.session = aiohttp.ClientSession()
        self.blobs = BlobClient(self.session)
        password = lambda jid: self.password or XmppEndpoint.password_for(jid)  # noqa: E731
        port = endpoint.port
        self.repository = RepositoryAgent(jids["repository"], password(jids["repository"]),
                                          root=state / "blobs", **_xmpp(port))
        await start_agent(self.repository, endpoint)
        self.services.append(self.repository)
        blackboard = BlackboardAgent(jids["blackboard"], password(jids["blackboard"]),
                                     db_path=state / "blackboard.sqlite3",
                                     masters=(jids["master"],), **_xmpp(port))
        analyst = AnalystAgent(jids["analyst"], password(jids["analyst"]), blobs=self.blobs,
                               variant=self.variant, **_xmpp(port))
        master = MasterAgent(jids["master"], password(jids["master"]),
                             services=Services(df=self.info.df, analyst=jids["analyst"],
                                               blackboard=jids["blackboard"],
                                               repository_url=self.repository.base_url),
                             blobs=self.blobs, state_dir=state, **_xmpp(port))
        for agent in (blackboard, analyst, master):
            await start_agent(agent, endpoint)
            self.services.append(agent)
        self.jids = jids
        client_jid = endpoint.unique_jid("user")
        self.client = FipaAgent(client_jid, password(client_jid), **_xmpp(port))
        await start_agent(self.client, endpoint)
        self._start_render_agents(endpoint, endpoint.domain)

    def _start_render_agents(self, endpoint: XmppEndpoint, domain: str) -> None:
        total = self.threads or os.cpu_count() or 1
        count = max(0, self.agents)
        for i in range(count):
            share = max(1, total // count) if count else 1
            name = f"render-{i + 1}-{uuid.uuid4().hex[:6]}"
            jid = endpoint.jid(name)
            command = [sys.executable, "-m", "magarro.agents.cli", "agent",
                       "--xmpp", f"{endpoint.domain}:{endpoint.port}", "--domain", domain,
                       "--ams", self.info.ams, "--name", name,
                       "--password", self.password or XmppEndpoint.password_for(jid),
                       "--threads", str(share)]
            if self.rules:
                command += ["--rules", str(self.rules)]
            if self.variant:
                command += ["--variant", self.variant]
            log = open(self.info.run_dir / f"{name}.log", "wb")
            process = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT,
                                       start_new_session=True, env=os.environ.copy())
            log.close()
            self.processes.append((jid, process))

    async def _stop(self) -> None:
        for _, process in self.processes:
            _signal_group(process, signal.SIGTERM)
        deadline = time.monotonic() + 5.0
        for _, process in self.processes:
            while process.poll() is None and time.monotonic() < deadline:
                await asyncio.sleep(0.05)
            if process.poll() is None:
                _signal_group(process, signal.SIGKILL)
                process.wait(timeout=5)
        self.processes.clear()
        for agent in reversed([a for a in (self.client, *self.services) if a is not None]):
            try:
                await asyncio.wait_for(agent.stop(), 3.0)
            except Exception:  # noqa: BLE001 (stopping: go on with the rest)
                pass
        self.services.clear()
        if self.session is not None:
            await self.session.close()
        if self.live is not None:
            await self.live.close()
        if self.platform is not None:
            await self.platform.__aexit__(None, None, None)

    # -- use ------------------------------------------------------------------------------------

    def agent_processes(self) -> list[tuple[str, subprocess.Popen]]:
        return list(self.processes)

    async def render(self, work: WorkRequest, *, timeout: float = 24 * 3600.0,
                     on_progress=None):
        """Sends the work to the Master and waits for its answer (an `Outcome`)."""
        watcher = asyncio.ensure_future(self._watch(work.work_id, on_progress)) \
            if on_progress else None
        try:
            return await self.client.request(self.jids["master"], work, ontology=RENDERING,
                                             timeout=timeout)
        finally:
            if watcher:
                watcher.cancel()

    async def _watch(self, work_id: str, on_progress) -> None:
        started = time.monotonic()
        while True:
            await asyncio.sleep(1.0)
            outcome = await self.client.query(self.jids["blackboard"], BbQuery(id_work=work_id),
                                              ontology=BLACKBOARD, timeout=5.0)
            if outcome.ok and isinstance(outcome.content, BbRows):
                rows = outcome.content.rows
                done = sum(1 for r in rows if r.state is TaskState.DONE)
                on_progress(done, outcome.content.total, time.monotonic() - started)

    async def fetch(self, ref) -> bytes:
        return await self.blobs.fetch(ref)

    async def store(self, data: bytes):
        return await self.blobs.upload(self.repository.base_url, data)


def _xmpp(port: int) -> dict:
    return {"port": port}


def _signal_group(process: subprocess.Popen, sig: int) -> None:
    try:
        os.killpg(process.pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


__all__ = ["PlatformError", "RenderFarm"]
