"""The Master's queue of works and frames (issue 14 items 1 and 2), served in magarro-farm.

`FarmQueue` holds the works (persisted by `magarro.agents.queue_store`), starts their frames as
`magarro.agents.work_queue` decides (at most `MAX_ACTIVE_RUNS` at once, highest priority first),
and runs each frame through the Master's one-work path (analysis, announcement, auctions,
composition), whose rounds ask `control_of` whether the run is paused or cancelled and
`share_agents` which free agents they may call. Each finished frame is written at once into
the work's output folder (`<state>/outputs/<work id>/out_0001.exr`, `.png`, `.json`; `out.exr`
... for a work without frames) and its blob refs go into the frame's `frame-status`.

Conversations (docs/ontology-farm.md): `submit-work` and `control-work` (fipa-request),
`queue-query` (fipa-query), and fipa-subscribe on `queue-query`: a `queue-status` inform each
time the status changes, coalesced to at most one per `NOTIFY_PERIOD_S`.
A `work-request` (magarro render --xmpp) is queued too, at priority 0, and its conversation ends
with the frame's result as before.
"""

from __future__ import annotations

import asyncio
import json
import logging
import sqlite3
import time
from dataclasses import dataclass
from pathlib import Path

import msgspec

from magarro.agents import work_queue
from magarro.agents.master_composition import rebased
from magarro.agents.queue_store import QueueStore, QueuedWork, new_work
from magarro.ontology.farm import (
    FARM, Action, AgentView, FrameState, FrameStatus, QueueQuery, QueueStatus, SubmitWork,
    TaskView, WorkState, WorkStatus,
)
from magarro.ontology.rendering import WorkRequest, WorkResult

log = logging.getLogger("magarro.master.queue")

NOTIFY_PERIOD_S = 0.25      # at most four queue-status informs a second per subscriber
MAX_TASK_VIEWS = 1024


@dataclass(frozen=True, slots=True)
class RunControl:
    """What the queue says about one run (a frame of a work) to the auction loop."""

    priority: int = 0
    order: int = 0
    frame_index: int = 0
    paused: bool = False
    cancelled: bool = False


class WorkCancelled(Exception):
    pass


def run_id_of(work: QueuedWork, index: int) -> str:
    """The frame's id for the Analyst, the Blackboard and the agents (the work's own id for a
    work without frames): stable, so a resumed frame reuses its analysis and finished tiles."""
    if work.submit.frames is None:
        return work.work_id
    return f"{work.work_id}.f{work.frames[index].frame:04d}"


def output_names(work: QueuedWork, index: int) -> str:
    base = work.submit.output_name
    return base if work.submit.frames is None else f"{base}_{work.frames[index].frame:04d}"


class FarmQueue:
    def __init__(self, master, state_dir: Path) -> None:
        self.master = master
        self.output_root = Path(state_dir) / "outputs"
        self.store_path = Path(state_dir) / "queue.sqlite3"
        self.store: QueueStore | None = None
        self.works: dict[str, QueuedWork] = {}
        try:
            self._open()
        except (sqlite3.Error, OSError) as error:   # e.g. a full disk: said when a work comes
            log.error("the queue cannot be kept in %s: %s", self.store_path, error)
        self.active: dict[str, tuple[str, int, asyncio.Task]] = {}   # run id -> work, frame
        self.counts: dict[str, tuple[int, int]] = {}    # run id -> (tasks, done) once finished
        self.waiters: dict[str, list[asyncio.Future]] = {}  # work id -> work-requests' results
        self.subscriptions: list[list] = []     # [subscription, queue-query, last text sent]
        self.agents: list[str] = []
        self.seen: dict[str, tuple[float, float, int]] = {}   # agent -> V_cp, credits, failures
        self.changed = asyncio.Event()
        self._loop_task: asyncio.Task | None = None

    def _open(self) -> QueueStore:
        if self.store is None:
            store = QueueStore(self.store_path)
            self.works = {w.work_id: w for w in store.load()}
            self.store = store
        return self.store

    # -- the Master's side ------------------------------------------------------------------

    def start(self) -> None:
        self._loop_task = asyncio.ensure_future(self._schedule())

    async def stop(self) -> None:
        for _, _, task in list(self.active.values()):
            task.cancel()
        if self._loop_task is not None:
            self._loop_task.cancel()
        if self.store is not None:
            self.store.close()

    def control_of(self, run_id: str) -> RunControl:
        entry = self.active.get(run_id)
        if entry is None:
            return RunControl()
        work = self.works[entry[0]]
        return RunControl(priority=work.priority, order=work.seq, frame_index=entry[1],
                          paused=work.state is WorkState.PAUSED,
                          cancelled=work.state is WorkState.CANCELLED)

    def referenced_blobs(self) -> set[str]:
        """Scenes of works that may still run (the Repository keeps them)."""
        keep = set()
        for work in self.works.values():
            if work.state not in work_queue.FINAL:
                keep.add(work.submit.request.scene.sha256)
                keep.update(ref.sha256 for ref in work.submit.frame_scenes)
        return keep

    # -- requests ---------------------------------------------------------------------------

    def submit(self, submit: SubmitWork) -> QueuedWork:
        """Queues a work (ValueError: its id is queued or running already, or its frames and
        scenes do not match)."""
        FARM.decode(FARM.encode(submit))
        try:
            store = self._open()
        except (sqlite3.Error, OSError) as error:
            raise ValueError(f"the queue cannot be kept in {self.store_path}: {error}") from None
        frames = submit.frames.frames() if submit.frames is not None else []
        if submit.frame_scenes and len(submit.frame_scenes) != len(frames):
            raise ValueError(f"{len(submit.frame_scenes)} frame scenes for {len(frames)} frames")
        old = self.works.get(submit.request.work_id)
        if old is not None and old.state not in work_queue.FINAL:
            raise ValueError(f"work {old.work_id} is already {old.state.value}")
        work = new_work(submit, seq=store.next_seq())
        self.works[work.work_id] = work
        store.save(work)
        log.info("work=%s queued: priority %d, %d frame(s)", work.work_id, work.priority,
                 len(work.frames))
        self.changed.set()
        return work

    def control(self, work_id: str, action: Action) -> WorkState:
        work = self.works.get(work_id)
        if work is None:
            raise ValueError(f"unknown work {work_id!r}")
        target = work_queue.control(work.state, action)
        if action is Action.RETRY:
            work.frames = [f if f.state is FrameState.DONE and work.state is not WorkState.DONE
                           else FrameStatus(frame=f.frame) for f in work.frames]
            work.reason, work.finished_at = "", 0.0
        if action is Action.RESUME and any(e[0] == work_id for e in self.active.values()):
            target = WorkState.RUNNING
        if action is Action.CANCEL:
            work.finished_at = time.time()
            work.frames = [f if f.state is FrameState.DONE else
                           msgspec.structs.replace(f, state=FrameState.CANCELLED)
                           for f in work.frames]
            for waiter in self.waiters.pop(work_id, []):
                if not waiter.done():
                    waiter.set_exception(WorkCancelled(f"work {work_id} was cancelled"))
        work.state = target
        self.store.save(work)
        log.info("work=%s %s: now %s", work_id, action.value, target.value)
        self._wake_runs(work_id)
        self.changed.set()
        return target

    async def render(self, request: WorkRequest) -> WorkResult:
        """A work-request: queued at priority 0 (a finished work of that id runs again: its
        tiles come from the Blackboard; one queued or running already is joined); the result
        of its one frame."""
        old = self.works.get(request.work_id)
        if old is not None and old.state in work_queue.FINAL:
            del self.works[request.work_id]
            old = None
        if old is None:
            self.submit(SubmitWork(request=request))
        waiter = asyncio.get_event_loop().create_future()
        self.waiters.setdefault(request.work_id, []).append(waiter)
        return await waiter

    # -- status -----------------------------------------------------------------------------

    def status(self, query: QueueQuery | None = None) -> QueueStatus:
        works = [w for w in sorted(self.works.values(), key=lambda w: w.seq)
                 if query is None or query.work_id is None or w.work_id == query.work_id]
        return QueueStatus(works=tuple(self._work_status(w) for w in works),
                           agents=tuple(self._agent_views()))

    def _work_status(self, work: QueuedWork) -> WorkStatus:
        total = done = 0
        views: list[TaskView] = []
        # The preview (dashboard): the newest partial composition of a running frame, else
        # the image of the last finished frame.
        finished = [f.output_png for f in work.frames if f.output_png is not None]
        preview = finished[-1] if finished else None
        for index, frame in enumerate(work.frames):
            run_id = run_id_of(work, index)
            run = self.master.runs.get(run_id)
            if run is not None and run.preview is not None:
                preview = run.preview
            if run is not None:
                progress = run.progress
                total += len(progress.complexity)
                done += len(progress.done)
                for outline in run.analysis.tasks[: max(0, MAX_TASK_VIEWS - len(views))]:
                    tid = outline.task_id
                    assigned = progress.assigned.get(tid)
                    finished = progress.done.get(tid)
                    views.append(TaskView(
                        task_id=tid, frame=frame.frame, rect=outline.rect,
                        state="done" if finished else "assigned" if assigned else "open",
                        agent=(finished.agent if finished else
                               assigned.agent if assigned else "")))
            elif run_id in self.counts:
                total += self.counts[run_id][0]
                done += self.counts[run_id][1]
        return WorkStatus(
            work_id=work.work_id, scene=work.submit.request.scene_name[:4096],
            priority=work.priority, state=work.state, frames=tuple(work.frames),
            tasks_total=total, tasks_done=done, submitted_at=work.submitted_at,
            started_at=work.started_at, finished_at=work.finished_at,
            waiting_for=self._waiting_for(work), tasks=tuple(views), reason=work.reason[:4096],
            preview=preview,
            output=str(self.output_root / work.work_id)[:4096])

    def _waiting_for(self, work: QueuedWork) -> str:
        if work.state is WorkState.PAUSED:
            return "paused"
        if work.state is WorkState.QUEUED:
            ahead = sum(1 for w in self.works.values() if w is not work
                        and w.state in (WorkState.QUEUED, WorkState.RUNNING)
                        and (-w.priority, w.seq) < (-work.priority, work.seq))
            return f"{ahead} work(s) ahead in the queue" if ahead else "a free slot"
        if work.state is WorkState.RUNNING and not self.agents:
            return "no render agent at the DF"
        if work.state is WorkState.RUNNING:   # a run no agent may take ("no agent with tag X")
            for index in range(len(work.frames)):
                run = self.master.runs.get(run_id_of(work, index))
                if run is not None and run.waiting_for:
                    return run.waiting_for
        return ""

    @staticmethod
    def _failures(run, name: str) -> int:
        return sum(1 for fs in run.progress.history.by_task.values() for f in fs
                   if f.agent == name)

    def _remember(self, run) -> None:
        """A finished run's figures of its agents, added to what the farm knows of them."""
        for name in run.agents | set(run.vcp):
            vcp, credit, failures = self.seen.get(name, (0.0, 0.0, 0))
            self.seen[name] = (run.vcp.get(name, vcp), credit + run.progress.ledger.credit(name),
                               failures + self._failures(run, name))

    def _agent_views(self) -> list[AgentView]:
        """Each agent at the DF: what it does now, its last V_cp, its credits and failures
        over the works of this Master (finished runs and running ones)."""
        views = []
        runs = list(self.master.runs.values())
        isolated = self.master.failures.isolated()
        for name in self.agents:
            vcp, credit, failures = self.seen.get(name, (0.0, 0.0, 0))
            state, work_id = "idle", ""
            for run in runs:
                if name in run.progress.busy_agents():
                    state, work_id = "rendering", run.work.work_id
                elif name in run.bidding and state == "idle":
                    state = "bidding"
                vcp = run.vcp.get(name, vcp)
                credit += run.progress.ledger.credit(name)
                failures += self._failures(run, name)
            views.append(AgentView(name=name, vcp=min(max(vcp, 0.0), 1e6), credits=credit,
                                   failures=failures, state=state, work_id=work_id,
                                   capabilities=self.master.capabilities.get(name),
                                   isolated=name in isolated))
        return views

    def subscribe(self, subscription, query: QueueQuery) -> None:
        self.subscriptions.append([subscription, query, ""])
        self.changed.set()

    def unsubscribe(self, subscription) -> None:
        self.subscriptions = [s for s in self.subscriptions if s[0] is not subscription]

    # -- the scheduler ----------------------------------------------------------------------

    async def _schedule(self) -> None:
        """One turn per event: a work submitted or controlled, a frame ended, a subscriber,
        any run's change (the Master's `WakeGroup`) or the DF's (its subscription). Informs are
        coalesced to one per `NOTIFY_PERIOD_S`; the only timers are that and the end of an
        agent's isolation (shown in agent-view), which no message announces."""
        seen, last_notify = -1, -float("inf")
        while True:
            held = False   # an inform held back by the coalescing
            try:
                directory = self.master.directory
                if directory.version != seen:   # no message: the subscription's view
                    seen = directory.version
                    self.agents = await self.master.render_agents()
                self._start_frames()
                now = time.monotonic()
                held = now - last_notify < NOTIFY_PERIOD_S
                if not held:
                    last_notify = now
                    await self._notify()
            except asyncio.CancelledError:
                raise
            except Exception:  # noqa: BLE001 (the queue must outlive one bad turn)
                log.exception("queue scheduler turn failed")
            self.changed.clear()
            ends = [until - time.time() for until in self.master.failures.isolated().values()]
            if held:
                ends.append(last_notify + NOTIFY_PERIOD_S - time.monotonic())
            try:
                await asyncio.wait_for(self.changed.wait(),
                                       timeout=max(min(ends), 0.01) if ends else None)
            except TimeoutError:
                pass

    def _start_frames(self) -> None:
        waiting = [work_queue.Candidate(work_id=w.work_id, frame_index=i, priority=w.priority,
                                        order=w.seq, state=w.state)
                   for w in self.works.values() for i, f in enumerate(w.frames)
                   if f.state is FrameState.WAITING]
        # A paused frame keeps its run (its tiles so far) but not its slot.
        running = sum(1 for owner, _, _ in self.active.values()
                      if self.works[owner].state is not WorkState.PAUSED)
        for chosen in work_queue.frames_to_start(waiting, running):
            work = self.works[chosen.work_id]
            index = chosen.frame_index
            run_id = run_id_of(work, index)
            work.frames[index] = msgspec.structs.replace(work.frames[index],
                                                         state=FrameState.RUNNING)
            if work.state is WorkState.QUEUED:
                work.state = WorkState.RUNNING
                work.started_at = work.started_at or time.time()
            self.store.save(work)
            task = asyncio.ensure_future(self._run_frame(work, index, run_id))
            self.active[run_id] = (work.work_id, index, task)

    async def _run_frame(self, work: QueuedWork, index: int, run_id: str) -> None:
        submit = work.submit
        scene = submit.frame_scenes[index] if submit.frame_scenes else submit.request.scene
        # A queue resumed by a restarted farm holds the last Repository's URLs (its port
        # changes; the blobs, in the state folder, stay).
        scene = rebased(scene, self.master.services.repository_url)
        request = msgspec.structs.replace(submit.request, work_id=run_id, scene=scene,
                                          requires=submit.requires or submit.request.requires)
        state, reason, refs, result, caught = FrameState.FAILED, "", {}, None, None
        try:
            result = await self.master.run_one(request)
            refs = await self._write_frame(work, index, result)
            state = FrameState.DONE
        except WorkCancelled:
            state, reason = FrameState.CANCELLED, "cancelled"
        except asyncio.CancelledError:
            raise
        except Exception as error:  # noqa: BLE001 (WorkError, blob or disk errors: the frame)
            reason, caught = str(error)[:4000], error
            log.warning("work=%s frame %s failed: %s", work.work_id,
                        work.frames[index].frame, reason)
        finally:
            run = self.master.runs.pop(run_id, None)
            if run is not None:
                self.counts[run_id] = (len(run.progress.complexity), len(run.progress.done))
                self._remember(run)
            self.active.pop(run_id, None)
            self.changed.set()
        if work.state is WorkState.CANCELLED:
            state = FrameState.CANCELLED if state is not FrameState.DONE else state
        work.frames[index] = FrameStatus(frame=work.frames[index].frame, state=state,
                                         reason=reason, **refs)
        self._settle(work, reason)
        if work.state in work_queue.FINAL:
            for waiter in self.waiters.pop(work.work_id, []):
                if waiter.done():
                    continue
                if state is FrameState.DONE and result is not None:
                    waiter.set_result(msgspec.structs.replace(result, work_id=work.work_id))
                else:
                    waiter.set_exception(caught or WorkCancelled(
                        f"work {work.work_id} was cancelled"))

    def _settle(self, work: QueuedWork, reason: str) -> None:
        state = work_queue.work_state_of([f.state.value for f in work.frames], work.state)
        if state is not work.state and state in work_queue.FINAL:
            work.finished_at = time.time()
            if state is WorkState.FAILED:
                work.reason = reason or "a frame failed"
            log.info("work=%s %s", work.work_id, state.value)
        work.state = state
        self.store.save(work)
        self.changed.set()

    async def _write_frame(self, work: QueuedWork, index: int, result: WorkResult) -> dict:
        """The frame's image (EXR, PNG) and report into the work's output folder, now."""
        blobs = self.master.blobs
        exr = await blobs.fetch(result.image_exr)
        png = await blobs.fetch(result.image_png)
        report = await blobs.fetch(result.report)
        folder = self.output_root / work.work_id
        base = output_names(work, index)
        details = json.loads(report)
        details["frame"] = work.frames[index].frame if work.submit.frames is not None else None
        details["queue_work_id"] = work.work_id

        def write() -> None:
            folder.mkdir(parents=True, exist_ok=True)
            (folder / f"{base}.exr").write_bytes(exr)
            (folder / f"{base}.png").write_bytes(png)
            (folder / f"{base}.json").write_text(json.dumps(details, indent=1))

        await asyncio.to_thread(write)
        log.info("work=%s frame %s written to %s/%s.*", work.work_id,
                 work.frames[index].frame, folder, base)
        return {"output_exr": result.image_exr, "output_png": result.image_png,
                "report": result.report}

    def _wake_runs(self, work_id: str) -> None:
        for run_id, (owner, _, _) in self.active.items():
            run = self.master.runs.get(run_id)
            if owner == work_id and run is not None:
                run.changed.set()

    async def _notify(self) -> None:
        """One queue-status to each subscriber whose view changed since its last one."""
        self.subscriptions = [s for s in self.subscriptions if s[0].active]
        for entry in list(self.subscriptions):
            subscription, query, last = entry
            status = self.status(query)
            text = FARM.encode(status)
            if text != last:
                entry[2] = text
                await subscription.notify(status, ontology=FARM.name)
