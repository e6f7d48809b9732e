"""A render farm on this machine: the platform, the MAgarRO services and render agent processes.

    async with RenderFarm(agents=2) as farm:
        async with farm.client() as client:
            outcome = await client.render(work_request, on_progress=print)

`RenderFarm` starts the FIPA platform (`magarro.platform.launcher.Platform`: the embedded XMPP
server on loopback, or an existing server with `xmpp=HOST[:PORT]`; AMS; DF), then in this
process the Model Repository, Blackboard, Analyst and Master agents, named in the AMS's platform
description so that render agents and clients find them from the AMS's address alone, and
`agents` render agent processes (`magarro agent`), each with its share of the CPU threads.
`magarro serve` keeps one running; `magarro render` starts one for one work, or joins a served
one with `--xmpp`.

For render agents on other machines (docs/multi-host.md), `bind` is the address the embedded
XMPP server and the Repository's HTTP server listen on, and `advertise` the host they are known
by (magarro.platform.bind_address): the JID domain, the certificate's name and the host of the
Repository URL that the AMS's platform description leads agents to.

On leaving, agent processes get SIGTERM, then SIGKILL, by process group; then the services and
the platform stop. Should this process die without leaving (SIGKILL), its agent processes and
its XMPP server get SIGTERM from the kernel (a parent-death signal, `AgentProcesses`).

Trust (docs/security.md): the services' passwords and the farm's join token come from the
platform's secrets in the state folder (owner-only); the AMS admits agents that present the
token, and the DF, Master, Blackboard and Repository act only for admitted agents. The farm's
own render agent processes get the token and their password in their environment, never on a
command line; `join_token` is what `magarro serve` prints for agents on other machines.

Faults (issue 11): the `state_dir` is locked for the farm's lifetime (`StateLock`: a second farm
on it is refused at once, naming the owner); Mitsuba is imported and its variant chosen once,
before any agent can use it from a worker thread; `broken()` returns, with the reason, as soon
as the farm can no longer work (its XMPP server exited, or a service lost its connection), so
that `magarro serve` exits non-zero instead of staying up with nothing behind it.
"""

from __future__ import annotations

import asyncio
import subprocess
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import aiohttp

from magarro.agents.analyst import AnalystAgent
from magarro.agents.blackboard import BlackboardAgent
from magarro.agents.agent_processes import AgentProcesses
from magarro.agents.blob_store import DEFAULT_MAX_TOTAL_BYTES, BlobClient
from magarro.agents.client import RenderClient
from magarro.agents.master import MasterAgent, Services
from magarro.agents.process_exits import ExitWatch
from magarro.agents.repository import RepositoryAgent
from magarro.agents.upload_credentials import UploadCredentials
from magarro.agents.state_lock import StateLock, StateLocked
from magarro.ontology.agent_management import ApService
from magarro.platform.bind_address import AddressError, resolve_bind
from magarro.platform.launcher import Platform, PlatformError, parse_xmpp_address, start_agent
from magarro.platform.xmpp_server import ServerError, XmppEndpoint, check_port_free

# A new agent benchmarks itself once (cached) and joins the AMS and DF: seconds, more on a cold
# machine where kernels compile.
AGENT_JOIN_TIMEOUT_S = 120.0


@dataclass
class RenderFarm:
    agents: int = 2
    threads: int | None = None          # CPU threads in all (default: all cores)
    xmpp: str | None = None
    bind: str | None = None             # the address this machine's servers listen on
    advertise: str | None = None        # the host agents elsewhere dial (default: bind's)
    port: int = 0                       # the embedded XMPP server's client port (0: a free one)
    repository_port: int = 0            # the Repository's HTTP port (0: a free one)
    password: str | None = None
    ca_file: Path | None = None         # the certificate of the server at `xmpp`, to verify it
    runs_root: Path | str = "runs"
    run_dir: Path | None = None
    state_dir: Path | None = None       # Blackboard, Repository and Master state (kept across runs)
    rules: Path | None = None
    variant: str | None = None
    live_view: bool = False             # serve the live trace viewer on a loopback port
    max_store_bytes: int = DEFAULT_MAX_TOTAL_BYTES  # the Repository's total quota
    ams_name: str = "ams"               # local parts of the AMS's and DF's JIDs (farms sharing
    df_name: str = "df"                 # one server, as tests do, need their own)
    live: object = field(default=None, init=False)
    platform: Platform | None = field(default=None, init=False)
    info: object = field(default=None, init=False)
    services: list = field(default_factory=list, init=False)
    repository: RepositoryAgent | None = field(default=None, init=False)
    session: aiohttp.ClientSession | None = field(default=None, init=False)
    blobs: BlobClient | None = field(default=None, init=False)
    render_agents: AgentProcesses | None = field(default=None, init=False)
    jids: dict = field(default_factory=dict, init=False)
    scratch: Path | None = field(default=None, init=False)   # blobs of a farm without --state
    _blackboard: object = field(default=None, init=False)
    _master: object = field(default=None, init=False)
    lock: StateLock | None = field(default=None, init=False)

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
        try:
            address = resolve_bind(self.bind, self.advertise)
        except AddressError as error:
            raise PlatformError(str(error)) from None
        if self.repository_port:  # refused before anything starts
            try:
                check_port_free(self.repository_port, address.bind, "--repository-port")
            except ServerError as error:
                raise PlatformError(f"the Repository's HTTP port: {error}") from None
        domain = parse_xmpp_address(self.xmpp)[0] if self.xmpp else address.host
        if self.state_dir is not None:
            try:
                self.lock = StateLock(self.state_dir).acquire()
            except (StateLocked, OSError) as error:
                raise PlatformError(str(error)) from None
        await self._import_mitsuba()
        jids = {kind: f"{kind}-{uuid.uuid4().hex[:8]}@{domain}" for kind in
                ("blackboard", "repository", "analyst", "master")}
        # The AMS names these services in its platform description (ap-description), so a
        # render agent given only the AMS's address finds them.
        self.platform = Platform(
            xmpp=self.xmpp, password=self.password, runs_root=self.runs_root, run_dir=self.run_dir,
            bind=self.bind, advertise=self.advertise, port=self.port,
            state_dir=self.state_dir, ams_name=self.ams_name, df_name=self.df_name,
            ca_file=self.ca_file,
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
        secrets, ams = self.platform.secrets, self.platform.ams
        password = lambda jid: self.password or secrets.password(jid)  # noqa: E731
        port = endpoint.port
        if self.state_dir is None:
            # Blobs (the scene, the tiles) of a one-off farm live in the cache and go with it:
            # runs/ keeps the image, the report and the logs, not a copy of the scene.
            from magarro.render.cache import run_folder
            self.scratch = run_folder("farm-blobs")
        credentials = UploadCredentials(secrets.repository_key, admission=ams)
        self.repository = RepositoryAgent(jids["repository"], password(jids["repository"]),
                                          root=self.scratch or state / "blobs", port=port,
                                          host=address.bind, advertise_host=address.url_host,
                                          http_port=self.repository_port,
                                          max_total_bytes=self.max_store_bytes,
                                          credentials=credentials, roots=self._referenced_blobs)
        await start_agent(self.repository, endpoint)
        self.services.append(self.repository)
        # The services in this process upload (images, reports) as the Master.
        self.blobs.remember_credential(self.repository.base_url, credentials.issue(jids["master"]))
        blackboard = BlackboardAgent(jids["blackboard"], password(jids["blackboard"]),
                                     db_path=state / "blackboard.sqlite3",
                                     masters=(jids["master"],), port=port, admission=ams)
        analyst = AnalystAgent(jids["analyst"], password(jids["analyst"]), blobs=self.blobs,
                               variant=self.variant, port=port)
        master = MasterAgent(jids["master"], password(jids["master"]),
                             services=Services(df=self.info.df, analyst=jids["analyst"],
                                               blackboard=jids["blackboard"],
                                               repository_url=self.repository.base_url),
                             blobs=self.blobs, state_dir=state, port=port, admission=ams)
        for agent in (blackboard, analyst, master):
            await start_agent(agent, endpoint)
            self.services.append(agent)
        self.jids = jids
        self._blackboard, self._master = blackboard, master
        self.render_agents = AgentProcesses(endpoint, self.info.ams, self.info.run_dir,
                                            token=self.info.join_token, rules=self.rules,
                                            variant=self.variant)
        self.render_agents.start(max(0, self.agents), threads=self.threads)
        await self._wait_for_agents(master, max(0, self.agents))

    async def _referenced_blobs(self) -> set[str]:
        """What the Repository keeps: the tiles the Blackboard's rows name and the scenes of
        the works running now (images and reports are fetched by the client within the
        Repository's grace period), and the scenes of queued works."""
        if self._blackboard is None or self._blackboard.store is None or self._master is None:
            raise RuntimeError("the farm is not started: no roots, nothing may be collected")
        keep = await self._blackboard.store.result_blobs()
        return keep | {run.work.scene.sha256 for run in self._master.runs.values()} \
            | self._master.queue.referenced_blobs()

    async def _import_mitsuba(self) -> None:
        """Imports Mitsuba and selects its variant here, in one thread, before any service can
        (the Analyst and the Master load scenes and images in worker threads)."""
        from magarro.render.variant import VariantError, select_variant

        try:
            await asyncio.to_thread(select_variant, self.variant)
        except VariantError as error:
            raise PlatformError(str(error)) from None

    async def broken(self) -> str:
        """Waits until the farm cannot work any more (its XMPP server exited, or the AMS, the
        DF or a service lost its connection); the reason, in one line."""
        return await self.platform.broken(also=self.services)

    async def _wait_for_agents(self, master: MasterAgent, count: int) -> None:
        """Until the agents started here offer `render` at the DF, so that a work starts with all
        of them; an agent process that exits first is an error naming its log. Woken by events
        only: the Master's DF subscription (an agent registered) and each process's exit."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + AGENT_JOIN_TIMEOUT_S
        mine = {jid for jid, _ in self.render_agents.processes}
        with ExitWatch(self.render_agents.processes) as exits:
            while count:
                changed = master.directory.changed()
                present = set(await master.render_agents()) & mine
                if len(present) >= count:
                    return
                if exits.first.done():
                    jid, process = exits.first.result()
                    log = self.info.run_dir / f"{jid.split('@')[0]}.log"
                    raise PlatformError(f"render agent {jid} exited with status "
                                        f"{process.returncode} before joining; see {log}")
                left = deadline - loop.time()
                if left <= 0:
                    raise PlatformError(f"only {len(present)} of {count} render agents joined "
                                        f"the DF within {AGENT_JOIN_TIMEOUT_S:.0f} s; see the "
                                        f"logs in {self.info.run_dir}")
                await asyncio.wait({changed, exits.first}, timeout=left,
                                   return_when=asyncio.FIRST_COMPLETED)

    async def _stop(self) -> None:
        if self.render_agents is not None:
            await self.render_agents.stop()
        for agent in reversed(self.services):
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
        if self.scratch is not None:
            import shutil
            shutil.rmtree(self.scratch, ignore_errors=True)
        if self.lock is not None:
            self.lock.release()
            self.lock = None

    # -- use ------------------------------------------------------------------------------------

    def client(self) -> RenderClient:
        """A client of this farm's platform (an async context manager)."""
        return RenderClient(self.info.endpoint, ams=self.info.ams, token=self.info.join_token)

    @property
    def join_token(self) -> str:
        return self.info.join_token

    def agent_processes(self) -> list[tuple[str, subprocess.Popen]]:
        return list(self.render_agents.processes) if self.render_agents else []


__all__ = ["PlatformError", "RenderFarm"]
