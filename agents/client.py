"""The user's side of a render: a client agent that hands works to the Master of a platform.

    async with RenderClient(endpoint, ams="ams@localhost") as client:
        ref = await client.store(scene_package_bytes)
        outcome = await client.render(WorkRequest(..., scene=ref), on_progress=print)

The client knows only the XMPP server and the AMS's JID (the paper's Start service): it asks
the AMS for the platform description (ap-description) to find the Master, the Blackboard and
the Model Repository, and the Repository for its HTTP blob server. It is a plain `FipaAgent`
with a fresh JID (a reused JID after a restart loses messages on pyjabber), so any number of
clients can use one platform at once.

A client is admitted like any agent (docs/security.md): it registers with the AMS presenting the
farm's join token (`token`), then asks the Repository, which answers with its upload credential.

A server that does not answer is a `PlatformError` within `CONNECT_TIMEOUT_S`
(`magarro.agents.server_answers`); a connection lost while a work runs ends `render` at once
with `ConnectionLost` (a PlatformError), and so does a platform that stops answering (its farm
process died on a server that lives on: the Blackboard, a service of the same farm as the
Master, silent for `patience` seconds), instead of waiting out the work's timeout (24 h by
default).
"""

from __future__ import annotations

import asyncio
import time
from dataclasses import dataclass

import aiohttp

from magarro.agents.blob_store import BlobClient
from magarro.agents.eligibility import advertised, is_empty
from magarro.agents.eligibility import waiting_for as eligibility_waiting_for
from magarro.agents.progress_line import pass_counts, shown_counts, stale_split
from magarro.agents.server_answers import require_server
from magarro.agents.service_directory import ServiceDirectory, ServiceUnavailable
from magarro.ontology.agent_management import (
    DfAgentDescription, ServiceDescription,
)
from magarro.agents.render_directory import RenderDirectory
from magarro.ontology.blackboard import (
    MAX_WATCH_S, ONTOLOGY_NAME as BLACKBOARD, BbProgress, BbQuery, BbRows, BbWatch, TaskState,
)
from magarro.ontology.rendering import (
    ONTOLOGY_NAME as RENDERING, Capabilities, WorkRequest,
)
from magarro.platform.agent import FipaAgent
from magarro.platform.launcher import PlatformError, start_agent
from magarro.platform.membership import MembershipError, join, search_df
from magarro.platform.xmpp_server import XmppEndpoint

SERVICES = ("master", "blackboard", "repository")
DISCOVERY_TIMEOUT_S = 10.0
PLATFORM_PATIENCE_S = 30.0   # the platform silent this long while a work runs: it is gone
CLOCK_S = 1.0                # the progress line's clock between changes: a redraw, no message
RESUBSCRIBE_S = 2.0          # after the Blackboard ended or refused the progress subscription


class ConnectionLost(PlatformError):
    """The XMPP connection ended while the client waited for the platform."""


@dataclass(frozen=True)
class Progress:
    """Where a work stands, as its Blackboard rows show it (see `phase_of`)."""

    phase: str
    done: int               # tasks (first passes) done, of `total`
    total: int
    elapsed: float          # seconds since the work was sent
    phase_elapsed: float    # seconds since this phase was first seen
    waiting_for: str = ""   # phase "waiting": why no agent takes the work ("no agent with tag X")
    passes_done: int = 0    # top-up passes done, of `passes` (rows `TASK:pK`)
    passes: int = 0


def phase_of(rows) -> str:
    """The work's phase from its Blackboard rows (see `phase_of_progress`)."""
    count = lambda state: sum(1 for r in rows if r.state is state)  # noqa: E731
    return phase_of_progress(BbProgress(id_work="w", total=len(rows),
                                        assigned=count(TaskState.ASSIGNED),
                                        done=count(TaskState.DONE)))


def phase_of_progress(progress: BbProgress) -> str:
    """The work's phase from its Blackboard counts: no rows yet, the Analyst is still
    partitioning the image; none awarded or done, the agents are profiling; some awarded or
    done, rendering; all done, the Master is composing the tiles."""
    if not progress.total:
        return "analysis"
    if progress.done == progress.total:
        return "composing"
    if progress.assigned or progress.done:
        return "rendering"
    return "profiling"


class RenderClient:
    """A connected client of one platform: `jids` of its services, blob access, `render`."""

    def __init__(self, endpoint: XmppEndpoint, *, ams: str | None = None,
                 token: str | None = None, patience: float = PLATFORM_PATIENCE_S) -> None:
        self.endpoint = endpoint
        self.patience = patience
        self.ams = ams or endpoint.jid("ams")
        self.token = token
        self.membership = None
        self.agent: FipaAgent | None = None
        self.session: aiohttp.ClientSession | None = None
        self.blobs: BlobClient | None = None
        self.directory: ServiceDirectory | None = None
        self.jids: dict[str, str] = {}
        self.repository_url = ""

    async def __aenter__(self) -> RenderClient:
        try:
            await self._start()
        except BaseException:
            await self.close()
            raise
        return self

    async def __aexit__(self, *exc) -> None:
        await self.close()

    async def _start(self) -> None:
        await require_server(self.endpoint.domain, self.endpoint.port)
        jid = self.endpoint.unique_jid("user")
        self.agent = FipaAgent(jid, XmppEndpoint.password_for(jid), port=self.endpoint.port)
        await start_agent(self.agent, self.endpoint)
        self.directory = ServiceDirectory(self.agent, self.ams, timeout=DISCOVERY_TIMEOUT_S)
        try:
            await self.directory.describe()
        except ServiceUnavailable as error:
            raise PlatformError(str(error)) from None
        try:  # registered with the AMS, kept alive by the membership's heartbeat
            self.membership = await join(self.agent, self.ams, token=self.token,
                                         timeout=DISCOVERY_TIMEOUT_S)
        except MembershipError as error:
            raise PlatformError(f"the platform at {self.ams} did not admit this client: {error}"
                                + ("" if self.token else " (no join token given: --token-file "
                                   "or --token, as `magarro serve` printed)")) from None
        try:
            for kind in SERVICES:
                self.jids[kind] = await self.directory.require(kind)
        except ServiceUnavailable as error:
            raise PlatformError(f"{error} (start it with `magarro serve`)") from None
        try:
            repository = await self.directory.repository()
        except ServiceUnavailable as error:
            raise PlatformError(str(error)) from None
        self.repository_url = repository.base_url
        self.session = aiohttp.ClientSession()
        self.blobs = BlobClient(self.session)
        self.blobs.remember_credential(self.repository_url, repository.credential)

    async def close(self) -> None:
        if self.session is not None:
            await self.session.close()
            self.session = None
        if self.membership is not None:
            membership, self.membership = self.membership, None
            try:
                await asyncio.wait_for(membership.leave(), 3.0)
            except Exception:  # noqa: BLE001 (closing: the AMS drops it when it goes silent)
                pass
        if self.agent is not None:
            try:
                await asyncio.wait_for(self.agent.stop(), 3.0)
            except Exception:  # noqa: BLE001 (closing: nothing left to do about it)
                pass
            self.agent = None

    # -- use ------------------------------------------------------------------------------------

    async def store(self, data: bytes):
        """Uploads `data` to the Model Repository; its `blob-ref`."""
        return await self.blobs.upload(self.repository_url, data)

    async def fetch(self, ref) -> bytes:
        return await self.blobs.fetch(ref)

    async def render(self, work: WorkRequest, *, timeout: float = 24 * 3600.0,
                     on_progress=None):
        """Sends the work to the Master and waits for its answer (an `Outcome`)."""
        watcher = asyncio.ensure_future(self._watch(work, on_progress, lease=timeout)) \
            if on_progress else None
        try:
            return await self.until_disconnected(self._while_platform_answers(
                work.work_id, self.agent.request(self.jids["master"], work, ontology=RENDERING,
                                                 timeout=timeout)))
        finally:
            if watcher:  # its subscriptions cancelled before the client may close
                watcher.cancel()
                await asyncio.gather(watcher, return_exceptions=True)

    async def _while_platform_answers(self, work_id: str, awaitable):
        """The result of `awaitable`, or ConnectionLost once the platform stays silent."""
        task = asyncio.ensure_future(awaitable)
        silence = asyncio.ensure_future(self._silence(work_id))
        try:
            await asyncio.wait({task, silence}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            silence.cancel()
        if task.done():
            return task.result()
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
        raise ConnectionLost(silence.result())

    async def _silence(self, work_id: str) -> str:
        """Returns (why) once the Blackboard has answered nothing for `patience` seconds. Polled:
        no XMPP event tells a client that an agent on a live server is gone (pyjabber sends no
        presence at all)."""
        check = max(0.5, min(10.0, self.patience / 3))
        heard = time.monotonic()
        while True:
            outcome = await self.agent.query(self.jids["blackboard"],
                                             BbQuery(id_work=work_id, limit=1),
                                             ontology=BLACKBOARD, timeout=check)
            now = time.monotonic()
            if outcome.kind != "timed-out":
                heard = now
                await asyncio.sleep(check)
            elif now - heard >= self.patience:
                return (f"the platform at {self.ams} stopped answering: its Blackboard "
                        f"{self.jids['blackboard']} was silent for {now - heard:.0f} s")

    async def until_disconnected(self, awaitable):
        """The result of `awaitable`, or ConnectionLost as soon as the connection ends."""
        task = asyncio.ensure_future(awaitable)
        event = getattr(self.agent.client, "disconnected_event", None)
        if event is None:
            return await task
        lost = asyncio.ensure_future(event.wait())
        try:
            await asyncio.wait({task, lost}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            lost.cancel()
        if task.done():
            return task.result()
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
        raise ConnectionLost(f"the connection to the XMPP server {self.endpoint.domain}:"
                             f"{self.endpoint.port} was lost while waiting for the work")
    # -- the queue (magarro-farm, docs/ontology-farm.md) ------------------------------------

    async def submit(self, submit, *, timeout: float = 30.0):
        """Queues a work (`submit-work`); the Outcome's content is `work-queued`."""
        from magarro.ontology.farm import ONTOLOGY_NAME as FARM

        return await self.agent.request(self.jids["master"], submit, ontology=FARM,
                                        timeout=timeout)

    async def control(self, work_id: str, action, *, timeout: float = 30.0):
        """cancel | pause | resume | retry a work; the Outcome's content is `done`, or the
        failure's reason says why not."""
        from magarro.ontology.farm import ONTOLOGY_NAME as FARM, Action, ControlWork

        return await self.agent.request(
            self.jids["master"], ControlWork(work_id=work_id, action=Action(action)),
            ontology=FARM, timeout=timeout)

    async def queue_status(self, work_id: str | None = None, *, timeout: float = 30.0):
        """The Master's `queue-status` (all works, or only `work_id`): an Outcome."""
        from magarro.ontology.farm import ONTOLOGY_NAME as FARM, QueueQuery

        return await self.agent.query(self.jids["master"], QueueQuery(work_id=work_id),
                                      ontology=FARM, timeout=timeout)

    async def watch_queue(self, on_status, work_id: str | None = None, *,
                          timeout: float = 24 * 3600.0):
        """Subscribes to the queue: `on_status(queue_status)` on every change; the handle's
        `await cancel()` ends it."""
        from magarro.ontology.farm import ONTOLOGY_NAME as FARM, QueueQuery

        return await self.agent.subscribe(self.jids["master"], QueueQuery(work_id=work_id),
                                          ontology=FARM, timeout=timeout,
                                          on_inform=lambda incoming: on_status(incoming.content))

    async def tasks(self, work_id: str):
        """The work's Blackboard rows (first page), or () when the Blackboard does not answer."""
        outcome = await self.agent.query(self.jids["blackboard"], BbQuery(id_work=work_id),
                                         ontology=BLACKBOARD, timeout=5.0)
        return outcome.content.rows if outcome.ok and isinstance(outcome.content, BbRows) else ()

    async def all_tasks(self, work_id: str) -> tuple | None:
        """Every Blackboard row of the work (all pages), or None when the Blackboard does not
        answer one of them."""
        rows, offset = [], 0
        while offset is not None:
            outcome = await self.agent.query(
                self.jids["blackboard"], BbQuery(id_work=work_id, offset=offset),
                ontology=BLACKBOARD, timeout=5.0)
            if not outcome.ok or not isinstance(outcome.content, BbRows):
                return None
            rows.extend(outcome.content.rows)
            offset = outcome.content.next_offset
        return tuple(rows)

    async def render_agents(self) -> dict[str, Capabilities | None]:
        """The agents offering `render` at the DF, with the capabilities they advertise."""
        template = DfAgentDescription(services=(ServiceDescription(type="render"),))
        try:
            return advertised(await search_df(self.agent, self.membership.df, template))
        except MembershipError:
            return {}

    async def waiting_for(self, work: WorkRequest) -> str:
        """Why no agent at the DF meets the work's requirement ("" when one does, or it has
        none), by the Master's own rule (`magarro.agents.eligibility`); the agents the Master
        cut off or isolated are its own to tell."""
        if is_empty(work.requires):
            return ""
        return eligibility_waiting_for(await self.render_agents(), work.requires)

    async def _watch(self, work: WorkRequest, on_progress, lease: float = 24 * 3600.0) -> None:
        """Calls `on_progress(Progress)` on every change of the work's Blackboard counts (a
        fipa-subscribe, `bb-watch`: the Blackboard informs after each write) and, for a work
        with a requirement, of the render agents at the DF (a DF subscription: phase "waiting"
        while none meets it); between changes once every `CLOCK_S` for the progress line's
        clock, which sends nothing."""
        started = time.monotonic()
        phase, since = "", started
        latest = BbProgress(id_work=work.work_id)
        changed = asyncio.Event()
        at_df = None if is_empty(work.requires) else \
            RenderDirectory(self.agent, self.membership.df)  # the DF's render agents

        split, split_at = None, float("-inf")   # the rows as tasks and top-up passes

        def on_inform(incoming) -> None:
            nonlocal latest
            if isinstance(incoming.content, BbProgress):
                latest = incoming.content
                changed.set()

        handle = None
        try:
            if at_df is not None:
                at_df.start()
            while True:
                if handle is None or handle.ended.done():
                    if handle is not None:
                        await asyncio.sleep(RESUBSCRIBE_S)
                    handle = await self._watch_blackboard(work.work_id, on_inform, lease)
                current, waiting = phase_of_progress(latest), ""
                if at_df is not None and current in ("analysis", "profiling"):
                    waiting = eligibility_waiting_for(at_df.capabilities(), work.requires) \
                        if at_df.live else await self.waiting_for(work)
                    current = "waiting" if waiting else current
                now = time.monotonic()
                if current != phase:
                    phase, since = current, now
                counts = shown_counts(split, latest)
                on_progress(Progress(phase=phase, done=counts.tasks_done, total=counts.tasks,
                                       elapsed=now - started, phase_elapsed=now - since,
                                       waiting_for=waiting, passes_done=counts.passes_done,
                                       passes=counts.passes))
                # tasks and top-up passes apart (agents/progress_line): the rows read after the
                # line is drawn (not to hold it up), at most once a CLOCK_S; once at first,
                # then only when rows were added or a pass finished
                if stale_split(split, latest) and now - split_at >= CLOCK_S:
                    split_at = now
                    rows = await self.all_tasks(work.work_id)
                    split = pass_counts(rows) if rows is not None else split
                    if shown_counts(split, latest) != counts:
                        continue        # drawn again at once
                changed.clear()
                informed = asyncio.ensure_future(changed.wait())
                wakes = {informed, handle.ended}
                if at_df is not None:
                    wakes.add(at_df.changed())
                await asyncio.wait(wakes, timeout=CLOCK_S, return_when=asyncio.FIRST_COMPLETED)
                informed.cancel()
        finally:
            if at_df is not None:
                await at_df.close()
            if handle is not None and handle.active and self.agent.client.is_connected():
                await asyncio.gather(asyncio.wait_for(handle.cancel(timeout=2.0), 3.0),
                                     return_exceptions=True)

    async def _watch_blackboard(self, work_id: str, on_inform, lease: float):
        """Subscribes to the work's progress at the Blackboard, which ends the subscription
        with this client's session (directed presence, as at the DF)."""
        blackboard = self.jids["blackboard"]
        self.agent.client.send_presence(pto=blackboard)
        return await self.agent.subscribe(
            blackboard, BbWatch(id_work=work_id, lease=min(max(lease, 1.0), MAX_WATCH_S)),
            ontology=BLACKBOARD, on_inform=on_inform, timeout=DISCOVERY_TIMEOUT_S)
