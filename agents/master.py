"""The Master agent: takes works, auctions their tasks, composes the tiles (workflow steps 3-8).

Role and protocols:
- fipa-request responder for `work-request` (magarro-rendering): agree at once, then inform a
  `work-result` (image and report as blobs in the Model Repository) or fail with `work-failed`;
  the work goes through the queue (`magarro.agents.master_queue`) at priority 0;
- the queue in magarro-farm (docs/ontology-farm.md): fipa-request `submit-work` and
  `control-work`, fipa-query and fipa-subscribe `queue-query`;
- fipa-request initiator to the Analyst (`analyse-scene`), to the render agents
  (`work-announcement`: fetch the scene, profile these tasks) and to the Blackboard (create the
  work, assign and release tasks);
- fipa-request initiator to the DF (search for `render` services);
- fipa-contract-net initiator, one auction round at a time per group of idle agents: cfp
  `call-for-bids` with the open tasks, bids resolved by credits (`magarro.agents.auction`), the
  winners accepted with their `render-task`, the others rejected; each `tile-result` or
  `task-failed` handled as it arrives.

State owned: one `WorkProgress` per running work (credits, failures, who renders what) and the
analysis of each work under `state_dir`, so that a restarted Master with the same work id reuses
the same tasks and the tiles the Blackboard says are done (nothing finished is rendered again).
A task whose agent fails, stays silent past its deadline or leaves the DF goes back to auction;
the work fails only once three different agents have failed one task.

Faults (issue 11): a work id is reserved from the request on (a second identical request is
refused while the first runs, also while it is being analysed); the first saved analysis of a
work id wins (created exclusively: a second Master that analysed the same work meanwhile uses
it), so the Blackboard's tasks and the saved analysis always agree; an agent must agree to an
announcement within `AGREE_TIMEOUT_S` (a silent DF registrant no longer stalls profiling for
the whole `ANNOUNCE_TIMEOUT_S`); an agent that left the DF and comes back (a hang that ended)
is announced the work again and bids again; the report names every agent that took part; a
Blackboard that cannot write (disk full) stops the work with that reason.

Capabilities (`magarro.agents.eligibility`): a work's cfps and announcements go only to the
agents whose DF entry meets its `requires`, less those cut off from it or isolated by the farm's
failure record (`magarro.agents.failure_record`, in `state_dir`). While nobody is left, the run's
`waiting_for` says why ("no agent with tag gpu"); a work with a requirement waits for a matching
agent for as long as it takes, woken by a DF subscription for such agents (fipa-subscribe
initiator, cancelled once it no longer waits). `capabilities` holds what each render agent
advertised at the last DF search, `failures` the farm's record (`isolated()`, `cut_off(work)`).
"""

from __future__ import annotations

import asyncio
import dataclasses
import hashlib
import json
import logging
import os
import shutil
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import msgspec

from magarro.agents import auction, eligibility
from magarro.agents.blob_store import BlobClient, BlobError
from magarro.agents.credits import TaskEnd
from magarro.agents.failure_record import FailureRecord
from magarro.agents.master_composition import (
    PreviewClock, compose_work, fetch_sums, fetch_tile, preview_png,
)
from magarro.agents.master_queue import FarmQueue, WorkCancelled
from magarro.agents.work_queue import Demand, share_agents
from magarro.agents.master_report import work_report
from magarro.agents.master_wake import WakeGroup, run_wake
from magarro.agents.render_directory import RenderDirectory
from magarro.agents.work_progress import WorkProgress
from magarro.agents.top_up import ENDGAME_S
from magarro.agents.work_timeline import WorkTimeline
from magarro.ontology.blackboard import (
    ONTOLOGY_NAME as BLACKBOARD, BbAddPass, BbCreateWork, BbErrorReason, BbQuery, BbRelease,
    BbRows, BbTask, TaskState,
)
from magarro.ontology.rendering import RENDERING as RENDERING_TERMS, pass_row_id, split_row_id
from magarro.ontology.rendering import (
    ONTOLOGY_NAME as RENDERING, AnalyseScene, Analysis, Bid, BlobRef, CallForBids, Capabilities,
    ChooseRoulette, Roulette,
    PrepareScene, ProfileReport, RenderTask, Rules, TaskFailed, TileResult,
    WorkAnnouncement, WorkFailed, WorkRequest, WorkResult,
)
from magarro.ontology.errors import ERROR_ONTOLOGY, error_content
from magarro.ontology.baseline import Baseline
from magarro.ontology.farm import (
    ONTOLOGY_NAME as FARM, ControlWork, Done, QueueQuery, SubmitWork, WorkQueued,
)
from magarro.platform.admission import AdmissionCheck, Everyone, not_admitted
from magarro.platform.agent import FipaAgent
from magarro.platform.interaction import (
    Incoming, Outcome as ConversationOutcome, Reply, agree, failure, inform, refused_because,
)

log = logging.getLogger("magarro.master")

RENDER_SERVICE = "render"
BID_DEADLINE_S = 5.0            # reply-by of a cfp
ANNOUNCE_TIMEOUT_S = 600.0      # fetch the scene, load it, profile its tasks
AGREE_TIMEOUT_S = 15.0          # an announced agent agrees at once (before fetching anything)
ANALYSIS_TIMEOUT_S = 1800.0
RESULT_TIMEOUT_S = 24 * 3600.0  # a contract net's results; the Master's own deadlines act first
NO_AGENT_PATIENCE_S = 60.0      # open tasks and no agent at all for this long: give up
MIN_FREE_BYTES = 1 << 20        # less free space than this under the state folder: full
REFUSED_REST_S = 1.0            # an agent that refused a run's cfp is not asked again sooner
CONTINUATION_GRACE_S = 0.5      # the end waits this long at most for a pilot continuation (one
# stuck behind another work's task of its agent, works of the queue at once, is left out)
# The end of a work (last result -> image shipped), until this Master measured its own: 0.1 s
# plus EXR + PNG encoding and uploads, about 1.5 us a pixel (0.56 s at 640x480, measured here).
END_FIXED_S = 0.1
END_PER_PIXEL_S = 1.5e-6


class WorkError(Exception):
    """A work that cannot be finished, with the failures that decided it."""

    def __init__(self, reason: str, *, task_id: str | None = None, failures=()) -> None:
        super().__init__(reason)
        self.task_id = task_id
        self.failures = tuple(failures)


@dataclass(frozen=True, kw_only=True)
class Services:
    """Where the Master finds the platform's services (from the AMS's ap-description)."""

    df: str
    analyst: str
    blackboard: str
    repository_url: str


@dataclass
class _Run:
    work: WorkRequest
    analysis: Analysis
    progress: WorkProgress
    agents: set[str] = field(default_factory=set)
    announced: set[str] = field(default_factory=set)
    pixels: dict = field(default_factory=dict)       # task id -> checked tile pixels
    bidding: set[str] = field(default_factory=set)
    changed: asyncio.Event = field(default_factory=asyncio.Event)   # a WakeGroup's member
    phases: dict[str, float] = field(default_factory=dict)
    vcp: dict[str, float] = field(default_factory=dict)
    rounds: int = 0
    took_part: set[str] = field(default_factory=set)  # every agent that profiled, ever
    departed: set[str] = field(default_factory=set)   # left the DF: announced again on return
    fatal: str = ""                                   # why the work must stop (disk full)
    started: float = 0.0                              # perf_counter at the work-request
    pilot: object = None                              # SumsAccumulator of the pilots' sums
    pilot_spp: int = 0
    continuations: dict = field(default_factory=dict)  # agent -> future of its continuation
    continuation_spp: int = 0       # samples of the pilot's continuation, planned, not yet added
    continuation_seconds: float = 0.0                 # its render seconds, once added
    merging: asyncio.Future | None = None             # the continuations into the pilot
    merge_started: bool = False                       # ... in a thread now: awaited, not cancelled
    profiles: dict = field(default_factory=dict)      # task id -> TaskCost
    allocation: object = None                         # rules.sample_allocation.Allocation
    figures: dict = field(default_factory=dict)       # task id -> TaskFigures (the pilots')
    in_flight: dict = field(default_factory=dict)     # task id -> (predicted s, monotonic award)
    measured: list = field(default_factory=list)      # (T_real, predicted s) of finished tasks
    task_measured: dict = field(default_factory=dict)  # task id -> (T_real, predicted s), passes summed
    kernels: dict[str, int] = field(default_factory=dict)   # agent -> kernels compiled
    row_spp: dict[str, int] = field(default_factory=dict)   # pass row -> samples awarded
    planned_s: dict[str, tuple] = field(default_factory=dict)  # row -> (pilot's s, expected s)
    timeline: WorkTimeline = field(default_factory=WorkTimeline)
    top_ups: dict[str, int] = field(default_factory=dict)   # top-up pass row -> its samples
    preview: BlobRef | None = None                   # the tiles so far, for the dashboard
    preview_clock: PreviewClock = field(default_factory=PreviewClock)
    resting: dict[str, float] = field(default_factory=dict)  # agent -> monotonic end of rest
    waiting_for: str = ""     # why no agent may be offered its tasks now ("" while some may)
    allocating: asyncio.Future | None = None         # the sample allocation (rules samples)
    rr_depth: int | None = None   # where roulette starts: the Analyst's choice, asked before
                                  # the prepare-scene (None: the scene's own)

    @property
    def by_samples(self) -> bool:
        return self.work.rules is Rules.SAMPLES

    @property
    def pilot_done(self) -> int:
        """Samples per pixel of the pilot the plan counts as done in every task it covers: its
        sums and its continuation's (rendering while the Master plans)."""
        return self.pilot_spp + self.continuation_spp

    @property
    def baseline(self) -> Baseline:
        """The work's baseline: the scene's own with the request's --spp / --max-depth (applied
        here only; the announcement and every render-task carry this one)."""
        return self.analysis.baseline.overridden(spp=self.work.spp, max_depth=self.work.max_depth,
                                                 rr_depth=self.rr_depth)


def _sample_weight(run: _Run, spp: int | None) -> float:
    """Rules samples: each task's samples weigh K / spp, K = the baseline's samples for the whole
    image, so the splat weight per unit area is the same in every task (next to the pilot's
    uniform samples of weight 1) and pixels at the edge of two tasks with different samples see
    the film's own filter, not one leaning to the denser side (render/pixel_kernel)."""
    if spp is None:
        return 1.0
    return min(1e6, max(1e-6, run.baseline.spp / spp))


SPEED_PRIOR_S = 1.0   # seconds of "as the pilot predicted" that the measured speed starts from


def _speed(run: _Run) -> float:
    """Measured over predicted seconds of the tasks finished so far, starting from the pilot's
    prediction (1) with the weight of SPEED_PRIOR_S seconds: one small task whose time is mostly
    a pass's fixed cost (30 ms at 640x480) or a moment of load must not swing the plan."""
    real = sum(r for r, _ in run.measured) + SPEED_PRIOR_S
    predicted = sum(p for _, p in run.measured) + SPEED_PRIOR_S
    return min(4.0, max(0.25, real / predicted))


class MasterAgent(FipaAgent):
    """`MasterAgent(jid, password, services=Services(...), blobs=BlobClient, state_dir=...)`."""

    def __init__(self, jid: str, password: str, *, services: Services, blobs: BlobClient,
                 state_dir: Path, max_agents: int | None = None,
                 admission: AdmissionCheck | None = None, **kwargs) -> None:
        super().__init__(jid, password, **kwargs)
        # Works only from admitted clients, tiles only from admitted agents (docs/security.md).
        self.admission: AdmissionCheck = admission or Everyone()
        self.services = services
        self.blobs = blobs
        self.state_dir = Path(state_dir)
        self.max_agents = max_agents
        self.agree_timeout = AGREE_TIMEOUT_S
        self.runs: dict[str, _Run] = {}
        self.reserved: set[str] = set()   # work ids requested and not finished (runs or not)
        self._background: set[asyncio.Future] = set()
        self.queue = FarmQueue(self, self.state_dir)
        self.failures = FailureRecord(self.state_dir)    # cut-offs and isolation, persisted
        self.capabilities: dict[str, Capabilities | None] = {}   # as the last DF search said
        self.wakes = WakeGroup()   # every run's `changed`: one run's event wakes all (shared agents)
        self.directory = RenderDirectory(self, services.df, on_change=self._directory_changed)
        self.wakes.listeners.append(self.queue.changed.set)   # its status shows the runs
        self.end_rate: float | None = None   # seconds per pixel of the end of the last works
        # (scene digest, variant, max_depth override) -> the Analyst's roulette choice
        self.roulettes: dict[tuple[str, str, int | None], int] = {}
        self._probing: set[tuple[str, str, int | None]] = set()   # probes asked, not answered

    async def setup(self) -> None:
        # One fipa-request responder for both ontologies: the content's type picks the handler.
        self.serve_requests(RENDERING, self._on_request)
        self.serve_queries(FARM, self._on_query)
        self.serve_subscriptions(FARM, self._on_subscribe, self._on_unsubscribe)
        self.queue.start()
        self.directory.start()

    async def stop(self) -> None:
        await self.directory.close()
        await self.queue.stop()
        await super().stop()

    async def _on_request(self, incoming: Incoming) -> Reply:
        if not self.admission.admitted(incoming.sender):
            return refused_because(not_admitted(incoming.sender, "ask the Master for a work"))
        match incoming.content:
            case WorkRequest() as work:
                # A second request for a work that one awaits is refused; a work the queue
                # holds without one (resumed by a restarted Master) is joined, not restarted.
                if work.work_id in self.reserved:
                    return refused_because(f"work {work.work_id} is already running")
                self.reserved.add(work.work_id)
                return agree(then=lambda: self._work(work))
            case SubmitWork() as submit:
                try:
                    queued = self.queue.submit(submit)
                except ValueError as error:
                    return refused_because(str(error))

                async def queued_reply() -> Reply:
                    return inform(WorkQueued(work_id=queued.work_id), ontology=FARM)
                return agree(then=queued_reply)
            case ControlWork() as control:
                try:
                    state = self.queue.control(control.work_id, control.action)
                except ValueError as error:
                    return failure(error_content(str(error)), ontology=ERROR_ONTOLOGY)
                return inform(Done(work_id=control.work_id, state=state.value), ontology=FARM)
            case other:
                return refused_because(f"{type(other).__name__} is not a work-request, "
                                       "submit-work or control-work")

    async def _on_query(self, incoming: Incoming) -> Reply:
        if not self.admission.admitted(incoming.sender):
            return refused_because(not_admitted(incoming.sender, "read the queue"))
        if not isinstance(incoming.content, QueueQuery):
            return refused_because(f"{type(incoming.content).__name__} is not a "
                                        "queue-query")
        return inform(self.queue.status(incoming.content), ontology=FARM)

    async def _on_subscribe(self, incoming: Incoming, subscription) -> Reply:
        if not self.admission.admitted(incoming.sender):
            return refused_because(not_admitted(incoming.sender, "watch the queue"))
        if not isinstance(incoming.content, QueueQuery):
            return refused_because(f"{type(incoming.content).__name__} is not a "
                                        "queue-query")
        self.queue.subscribe(subscription, incoming.content)
        return agree()

    async def _on_unsubscribe(self, subscription) -> None:
        self.queue.unsubscribe(subscription)

    # -- one work ------------------------------------------------------------------------------

    async def _work(self, work: WorkRequest) -> Reply:
        """A work-request: one work through the queue, answered with its result."""
        try:
            result = await self.queue.render(work)
        except WorkError as error:
            log.warning("work=%s failed: %s", work.work_id, error)
            return failure(WorkFailed(work_id=work.work_id, reason=str(error)[:4000],
                                      task_id=error.task_id, failures=error.failures[:16]))
        except (WorkCancelled, ValueError) as error:
            return failure(WorkFailed(work_id=work.work_id, reason=str(error)[:4000]))
        except Exception as error:  # noqa: BLE001 (blob or disk errors writing its output)
            return failure(WorkFailed(work_id=work.work_id, reason=f"{error}"[:4000]))
        finally:
            self.reserved.discard(work.work_id)
        return inform(result)

    async def run_one(self, work: WorkRequest) -> WorkResult:
        """One image of the queue (a work, or one frame of it): WorkError, WorkCancelled."""
        return await self._run_work(work, time.perf_counter())

    async def _run_work(self, work: WorkRequest, started: float) -> WorkResult:
        t0 = time.perf_counter()
        timeline = WorkTimeline(started=started)
        # Roulette (r11): the agents warm their kernels and render the pilot at the prepare-
        # scene's rr_depth, so it is chosen first (at most 2 kernels an agent): a choice made
        # before, at once; none yet, the scene's own, and a probe after the analysis.
        rr_depth, probe_later = await self._roulette(work)
        roulette_s = time.perf_counter() - t0
        # Not awaited: it runs beside the analysis; the announcement waits for the load anyway.
        preparing = asyncio.ensure_future(self._prepare_agents(work, timeline, rr_depth))
        self._background.add(preparing)
        preparing.add_done_callback(self._background.discard)
        analysis = await self._analysis(work)
        if probe_later:
            self._probe_roulette(work)
        phases = {"analysis": time.perf_counter() - t0}   # the roulette's wait included
        if work.rules is Rules.SAMPLES:
            phases["roulette"] = roulette_s
        timeline.phase("analysis", t0)
        progress = WorkProgress({t.task_id: t.complexity for t in analysis.tasks},
                                work_id=work.work_id)
        run = _Run(work, analysis, progress, phases=phases, started=started,
                   changed=self.wakes.event(), timeline=timeline, rr_depth=rr_depth)
        self.runs[work.work_id] = run
        await self._create_on_blackboard(run)
        if not progress.finished:
            t0 = time.perf_counter()
            await self._announce(run, preparing)
            phases["profiling"] = time.perf_counter() - t0
            timeline.phase("profiling", t0)
            if run.by_samples:
                # beside the first auction round (its cfp and bids): awards wait for it
                run.allocating = asyncio.ensure_future(self._allocate(run))
                if run.continuations:
                    run.merging = asyncio.ensure_future(self._merge_continuations(run))
            if self.queue.control_of(work.work_id).cancelled:
                raise WorkCancelled(f"work {work.work_id} was cancelled")
            t0 = time.perf_counter()
            await self._auction_until_done(run)
            phases["rendering"] = time.perf_counter() - t0
            timeline.phase("rendering", t0)
        timeline.rendering_end = timeline.now()
        t0 = time.perf_counter()
        if run.by_samples:
            await self._add_continuations(run)
        try:
            image_exr, image_png, composed = await compose_work(
                self.blobs, self.services.repository_url, analysis, progress, run.pixels,
                pilot=run.pilot if run.by_samples else None, pilot_spp=run.pilot_spp)
        except (BlobError, ValueError) as error:
            raise WorkError(f"composition failed: {error}") from None
        phases["composition"] = time.perf_counter() - t0
        timeline.phase("composition", t0)
        report = work_report(run, composed, seconds=time.perf_counter() - started)
        report_ref = await self.blobs.upload(self.services.repository_url,
                                             json.dumps(report, indent=1).encode())
        self._learn_end(run, time.perf_counter() - started - timeline.rendering_end)
        return WorkResult(work_id=work.work_id, image_exr=image_exr, image_png=image_png,
                          report=report_ref, seconds=max(1e-6, time.perf_counter() - started))

    async def _prepare_agents(self, work: WorkRequest, timeline: WorkTimeline,
                              rr_depth: int | None = None) -> dict[str, asyncio.Future]:
        """While the Analyst works, the render agents load the scene and build its kernel
        (about 1-3 s cold that would otherwise follow the analysis) and, rules samples, each
        renders its stripes of rows of the whole-image pilot (agents/pilot_plan): by agent, the
        future of its pilot's report and fetched sums (None without a report). Best effort: silence or a failure here
        changes nothing, the work-announcement loads what is missing, and profiles per task
        when no pilot came."""
        from magarro.agents.pilot_plan import continuation_samples, pilot_samples

        try:
            agents = eligibility.offered(  # only those its tasks may go to
                {a: self.capabilities.get(a) for a in await self.render_agents()}, work.requires,
                cut_off=self.failures.cut_off(work.work_id), isolated=self.failures.isolated())
            parts = len(agents) if work.rules is Rules.SAMPLES else 0
            pilot_spp = pilot_samples(work.spp) if parts and work.spp else None

            async def stripes(index: int, agent: str, pilot_pass: int = 0,
                              spp: int | None = None) -> ProfileReport | None:
                label = "continuation" if pilot_pass else ""
                timeline.begin(agent, "prepare", label=label)
                report = None
                try:
                    outcome = await self.request(agent, PrepareScene(
                        work_id=work.work_id, scene=work.scene, max_depth=work.max_depth,
                        rr_depth=rr_depth, variant=work.variant, pilot_index=index if parts else 0,
                        pilot_parts=parts, pilot_spp=spp, pilot_pass=pilot_pass),
                        ontology=RENDERING, timeout=ANNOUNCE_TIMEOUT_S)
                    if outcome.ok and isinstance(outcome.content, ProfileReport):
                        report = outcome.content
                except Exception as error:  # noqa: BLE001 (best effort, see above)
                    log.info("work=%s prepare-scene on %s: %s", work.work_id, agent, error)
                finally:
                    timeline.end(agent, "prepare", label=label,
                                 busy=(report.pilot_seconds or 0.0) if report else 0.0)
                return report

            async def continuation(index: int, agent: str, spp: int) -> tuple | None:
                report = await stripes(index, agent, 1, spp)
                if report is None or report.pilot is None or report.pilot_region is None \
                        or report.pilot_spp != spp:
                    return None
                sums, problem = await fetch_sums(self.blobs, report.pilot, report.pilot_region,
                                                 f"pilot continuation of {agent}")
                return None if problem else (report, sums)

            async def one(index: int, agent: str) -> tuple | None:
                report = await stripes(index, agent, 0, pilot_spp)
                if report is None or report.pilot is None or report.pilot_region is None:
                    return None if report is None else (report, None, None)
                # The continuation asked at once: the agent renders it while the others'
                # stripes come and the Master plans (agents/pilot_plan.CONTINUATION_SPP).
                extra = continuation_samples(work.spp, report.pilot_spp or 0) \
                    if work.spp and report.pilot_spp else 0
                more = None
                if extra:
                    more = asyncio.ensure_future(continuation(index, agent, extra))
                    self._background.add(more)
                    more.add_done_callback(self._background.discard)
                # The band's sums fetched as it comes, beside the analysis and the slower
                # agents' bands: fetched after all had come (4.9 MB a 640x240 band), the
                # announcement followed the last band by 60-80 ms here.
                return report, await fetch_sums(self.blobs, report.pilot, report.pilot_region,
                                                f"pilot of {agent}"), more

            futures = {a: asyncio.ensure_future(one(i, a)) for i, a in enumerate(agents)}
            for future in futures.values():
                self._background.add(future)
                future.add_done_callback(self._background.discard)
            return futures
        except asyncio.CancelledError:
            raise
        except Exception as error:  # noqa: BLE001 (best effort, see above)
            log.info("work=%s prepare-scene: %s", work.work_id, error)
            return {}

    async def _roulette(self, work: WorkRequest) -> tuple[int | None, bool]:
        """Rules samples: where Russian roulette starts in `work` (None: the scene's own), and
        whether to probe for later works. A choice made before (here, or the Analyst's cache) is
        used at once; without one the work renders at the scene's own and the Analyst probes
        after its analysis (`_probe_roulette`), beside the rendering: a probe costs 0.7-0.9 CPU
        s at 640x480 with its kernels compiled, 2.4-3.7 CPU s cold (mostly the path-count
        tracer's kernels), and a work that waited for it idled its agents that long (a 20 s
        cornell work waited 3.15 s, 15% of it, for the answer "the scene's own", run F in
        docs/benchmarks.md). Only a work worth it is probed (rules/roulette.worth_probing:
        20 s of budget or more, or without one PROBE_MIN_SAMPLES pixel samples, the Analyst
        tells). Rules paper: (None, False)."""
        from magarro.rules.roulette import worth_probing

        if work.rules is not Rules.SAMPLES:
            return None, False
        key = (work.scene.sha256, work.variant or "", work.max_depth)
        if key in self.roulettes:
            return self.roulettes[key], False
        known = await self._choose_roulette(work, probe=False)
        if known is not None:
            self.roulettes[key] = known
            return known, False
        return None, worth_probing(work.time_budget) and key not in self._probing

    def _probe_roulette(self, work: WorkRequest) -> None:
        """The Analyst's probe for `work`'s scene and depth, not awaited: after the work's
        analysis (the Analyst makes one Mitsuba call at a time), its answer for later works."""
        key = (work.scene.sha256, work.variant or "", work.max_depth)
        self._probing.add(key)

        async def probe() -> None:
            try:
                chosen = await self._choose_roulette(work, probe=True)
                if chosen is not None:
                    self.roulettes[key] = chosen
            finally:
                self._probing.discard(key)

        task = asyncio.ensure_future(probe())
        self._background.add(task)
        task.add_done_callback(self._background.discard)

    async def _choose_roulette(self, work: WorkRequest, *, probe: bool) -> int | None:
        """The Analyst's choose-roulette answer for `work` (its rr_depth), None on any failure
        (best effort: the scene's own)."""
        from magarro.rules.roulette import probe_min_samples

        try:
            outcome = await self.request(
                self.services.analyst, ChooseRoulette(
                    work_id=work.work_id, scene=work.scene, variant=work.variant,
                    max_depth=work.max_depth, probe=probe, spp=work.spp,
                    min_samples=probe_min_samples(work.time_budget)),
                ontology=RENDERING, timeout=ANALYSIS_TIMEOUT_S)
        except Exception as error:  # noqa: BLE001 (best effort, see above)
            log.info("work=%s choose-roulette: %s", work.work_id, error)
            return None
        if not outcome.ok or not isinstance(outcome.content, Roulette):
            log.info("work=%s choose-roulette: %s", work.work_id, outcome.reason or outcome.kind)
            return None
        return outcome.content.rr_depth

    async def _analysis(self, work: WorkRequest) -> Analysis:
        """The work's tasks: from an earlier run of this work (same id), else from the Analyst."""
        saved = self.state_dir / "works" / f"{work.work_id}.analysis.json"
        if saved.is_file():
            analysis = RENDERING_TERMS.decode(saved.read_text())
            if isinstance(analysis, Analysis):
                log.info("work=%s analysis reused from %s", work.work_id, saved)
                return analysis
        outcome = await self.request(
            self.services.analyst, AnalyseScene(work_id=work.work_id, scene=work.scene,
                                                level=work.level, tasks=work.tasks,
                                                variant=work.variant, max_depth=work.max_depth,
                                                probe_roulette=work.rules is Rules.SAMPLES),
            ontology=RENDERING, timeout=ANALYSIS_TIMEOUT_S)
        if not outcome.ok or not isinstance(outcome.content, Analysis):
            # The Analyst's failures carry a magarro-error term: its reason is the real one.
            why = outcome.reason or (f"{outcome.kind}, {outcome.content!r}" if outcome.content
                                     else outcome.kind)
            raise WorkError(f"the Analyst could not analyse the scene: {why}"[:2000])
        try:
            return await asyncio.to_thread(_keep_first_analysis, saved, outcome.content)
        except OSError as error:
            raise WorkError(f"cannot save the analysis in {saved.parent}: "
                            f"{error.strerror or error}") from None

    async def _create_on_blackboard(self, run: _Run) -> None:
        work_id = run.work.work_id
        tasks = tuple(BbTask(id_task=t.task_id, size=t.rect.size, complexity=t.complexity)
                      for t in run.analysis.tasks)
        created = await self._bb(BbCreateWork(id_work=work_id, tasks=tasks))
        if not created.ok:
            detail = getattr(created.content, "detail", "") or created.reason or created.content
            if getattr(created.content, "reason", None) is BbErrorReason.CONFLICT:
                raise WorkError(
                    f"the Blackboard holds work {work_id} with other tasks than its saved "
                    f"analysis ({self.state_dir / 'works'}); this state folder was shared by "
                    "another farm: render with another --state, or remove this one")
            raise WorkError(f"the Blackboard refused the work: {detail}")
        offset: int | None = 0
        while offset is not None:
            page = await self.query(self.services.blackboard,
                                    BbQuery(id_work=work_id, with_results=True, offset=offset),
                                    ontology=BLACKBOARD)
            if not page.ok or not isinstance(page.content, BbRows):
                raise WorkError(f"the Blackboard did not answer: {page.kind} {page.reason}")
            rows = []
            for row in page.content.rows:
                base, pass_index = split_row_id(row.id_task)
                if pass_index and row.state is TaskState.DONE:
                    if base not in run.progress.complexity:
                        continue
                    # a top-up pass an earlier run finished: its samples are in the image
                    run.progress.complexity[row.id_task] = run.progress.complexity[base]
                elif pass_index and row.state is not TaskState.ASSIGNED:
                    continue   # added by an earlier run and never finished: this run plans anew
                rows.append(row)
            for release in run.progress.restore(rows):  # the journal replayed
                await self._bb(release)
            offset = page.content.next_offset

    async def _bb(self, content, run: _Run | None = None):
        """One Blackboard write. One that the Blackboard could not store (disk full) stops the
        work (`run.fatal`): retrying cannot help, and each round would try again."""
        outcome = await self.request(self.services.blackboard, content, ontology=BLACKBOARD)
        if run is not None and not outcome.ok and \
                getattr(outcome.content, "reason", None) is BbErrorReason.INTERNAL_ERROR:
            run.fatal = run.fatal or f"the Blackboard failed: {outcome.content.detail}"
            run.changed.set()
        return outcome

    def _storage_full(self) -> str:
        """Why the state folder (Blackboard, Repository, analyses) cannot take writes, or ""."""
        try:
            free = shutil.disk_usage(self.state_dir).free
        except OSError as error:
            return f"the state folder {self.state_dir} is unreadable: {error.strerror}"
        if free < MIN_FREE_BYTES:
            return f"the disk of the state folder {self.state_dir} is full ({free} bytes free)"
        return ""

    # -- agents --------------------------------------------------------------------------------

    async def render_agents(self) -> list[str]:
        """The agents offering the `render` service at the DF now (at most `max_agents`), as the
        DF subscription shows them (`magarro.agents.render_directory`; a DF search while none
        is open); what each advertises is kept in `capabilities`."""
        found = {name: c for name, c in (await self.directory.render_agents()).items()
                 if self.admission.admitted(name)}
        names = sorted(found)
        names = names[: self.max_agents] if self.max_agents else names
        self.capabilities = {name: found[name] for name in names}
        return names

    def _directory_changed(self) -> None:
        """An agent came, left or changed at the DF: every run and the queue look again."""
        self.wakes.set_all()

    def _offered(self, run: _Run, names) -> list[str]:
        """The agents among `names` this work's tasks may be offered to now (by what they
        advertised at the last DF search); sets `run.waiting_for`."""
        agents = {name: self.capabilities.get(name) for name in names}
        cut_off, isolated = self.failures.cut_off(run.work.work_id), self.failures.isolated()
        run.waiting_for = eligibility.waiting_for(agents, run.work.requires, cut_off=cut_off,
                                                  isolated=isolated)
        return eligibility.offered(agents, run.work.requires, cut_off=cut_off, isolated=isolated)

    def _excluded(self, run: _Run) -> set[str]:
        """Agents of the run not to be offered its tasks now: cut off from it, or isolated."""
        return set(self.failures.cut_off(run.work.work_id)) | set(self.failures.isolated())

    async def _wait_for_offered(self, run: _Run) -> list[str]:
        """Until some agent may be offered the work's tasks. Without a requirement and with no
        render agent at all, for `NO_AGENT_PATIENCE_S` (then none); otherwise for as long as it
        takes: the DF subscription (`self.directory`) wakes it as an agent registers, and an
        isolation's end by its time."""
        deadline = time.monotonic() + NO_AGENT_PATIENCE_S
        said = False
        while True:
            change = self.directory.changed()
            agents = await self.render_agents()
            offered = self._offered(run, agents)
            if offered:
                break
            if not said:
                log.info("work=%s waiting: %s", run.work.work_id, run.waiting_for)
                said = True
            patient = bool(agents) or not eligibility.is_empty(run.work.requires)
            if not patient and time.monotonic() > deadline:
                return []
            ends = [until - time.time() for until in self.failures.isolated().values()]
            if not patient:
                ends.append(deadline - time.monotonic())
            await asyncio.wait({change}, timeout=max(min(ends), 0.05) if ends else None)
        if said:
            log.info("work=%s no longer waiting: %s", run.work.work_id, ", ".join(offered))
        return offered

    async def _announce(self, run: _Run, preparing: asyncio.Future | None = None) -> None:
        """Workflow step 4: every render agent fetches the scene and profiles some tasks; rules
        samples, the whole-image pilot the agents rendered beside the analysis stands for the
        per-task profiling (`_prepare_agents`), which is done only when no pilot came."""
        agents = await self._wait_for_offered(run)
        if not agents:
            raise WorkError("no render agent offers the render service at the DF")
        run.announced.update(agents)
        pending = [t for t in run.analysis.tasks if t.task_id not in run.progress.done]
        shares = {a: tuple(t.task_id for t in pending[i::len(agents)]) for i, a in enumerate(agents)}
        outcomes = None
        if preparing is not None and run.by_samples:
            # The announcement (nothing to profile) goes out beside the wait for the pilot's
            # stripes, not after it: an agent takes it without waiting for its render. After
            # the pilot it was 60-130 ms of both agents' time between their stripes and the
            # first award (cornell and hetero 640x480, warm works). Only if the pilot is left
            # out are the tasks profiled, by a second announcement (below).
            early = self._announced(run, {agent: self.request(
                agent, self._announcement(run, ()), ontology=RENDERING,
                timeout=ANNOUNCE_TIMEOUT_S, agree_timeout=self.agree_timeout)
                for agent in agents})
            outcomes, whole = await asyncio.gather(early, self._whole_pilot(run, preparing))
            if whole:
                shares = {a: () for a in agents}
            else:   # profiled one by one, by those that took the first announcement
                agents = [a for a, o in zip(agents, outcomes)
                          if o.ok and isinstance(o.content, ProfileReport)] or agents
                shares = {a: tuple(t.task_id for t in pending[i::len(agents)])
                          for i, a in enumerate(agents)}
                outcomes = None
        if outcomes is None:
            for agent in agents:
                run.timeline.begin(agent, "pilot")
            outcomes = await self._announced(run, {
                agent: self._timed(run, agent, self.request(
                    agent, self._announcement(run, shares[agent]), ontology=RENDERING,
                    timeout=ANNOUNCE_TIMEOUT_S, agree_timeout=self.agree_timeout))
                for agent in agents})
        for agent, outcome in zip(agents, outcomes):
            if outcome.ok and isinstance(outcome.content, ProfileReport):
                run.agents.add(agent)
                run.took_part.add(agent)
                run.vcp[agent] = outcome.content.vcp
                run.kernels[agent] = run.kernels.get(agent, 0) + outcome.content.kernels
                for cost in outcome.content.costs:
                    run.progress.costs[cost.task_id] = cost.cost
                    run.profiles[cost.task_id] = cost
                await self._add_pilot(run, agent, outcome.content)
            else:
                run.progress.events.append(f"{agent} did not take part: {outcome.kind} "
                                           f"{outcome.reason}"[:300])
        if not run.agents:
            raise WorkError("no render agent could load the scene: " + "; ".join(
                f"{a}: {o.kind} {o.reason}" for a, o in zip(agents, outcomes))[:3000])

    @staticmethod
    async def _timed(run: _Run, agent: str, request):
        """The announcement's outcome; its pilot interval closed as it comes (with the pilot's
        own render seconds), not when the slowest agent's has come too."""
        try:
            outcome = await request
        except BaseException:
            run.timeline.end(agent, "pilot", outcome="failed")
            raise
        report = outcome.content if outcome.ok else None
        busy = sum(c.profile_seconds for c in report.costs) \
            if isinstance(report, ProfileReport) else 0.0
        run.timeline.end(agent, "pilot", busy=busy)
        return outcome

    async def _announced(self, run: _Run, requests: dict) -> list:
        """The announcements' outcomes, in order; an agent that leaves the DF meanwhile (its
        process died while profiling) is not waited for."""
        tasks = {agent: asyncio.ensure_future(r) for agent, r in requests.items()}
        pending, dropped = set(tasks.values()), []
        while pending:  # woken by an answer or by a change at the DF
            change = self.directory.changed()
            done, _ = await asyncio.wait(pending | {change}, return_when=asyncio.FIRST_COMPLETED)
            pending -= done
            if pending and change.done():
                present = set(await self.render_agents())
                for agent, task in tasks.items():
                    if task in pending and present and agent not in present:
                        task.cancel()
                        pending.discard(task)
                        dropped.append(task)
                        run.departed.add(agent)
        await asyncio.gather(*dropped, return_exceptions=True)
        gone = ConversationOutcome(kind="cancelled", reason="left the platform while profiling")

        def outcome(task: asyncio.Future):
            if task.cancelled():
                return gone
            if task.exception() is not None:
                return ConversationOutcome(kind="failed", reason=f"{task.exception()}")
            return task.result()

        return [outcome(t) for t in tasks.values()]

    async def _whole_pilot(self, run: _Run, preparing: asyncio.Future) -> bool:
        """The prepare-scene pilots into the image and the tasks' costs (agents/pilot_plan);
        False when not every agent's stripes came (the tasks are then profiled one by one:
        every task has rows of every agent's stripes, so a missing share leaves no task
        measured whole)."""
        from magarro.agents.pilot_plan import pilot_costs, pilot_samples, pilot_stripes

        futures = await preparing
        baseline = run.baseline.spp
        run.pilot_spp = run.pilot_spp or pilot_samples(baseline)
        # Waited for as the announcements are: an agent that leaves the DF meanwhile (its
        # process died while rendering its stripes) is not waited for.
        results = await self._announced(run, futures) if futures else []
        a = run.analysis
        bands, missing = [], []
        continuations = {}
        for index, (agent, result) in enumerate(zip(futures, results)):
            stripes = pilot_stripes(index, len(futures), a.image_width, a.image_height)
            report, fetched, more = result if isinstance(result, tuple) else (None, None, None)
            if more is not None and report is not None:
                continuations[agent] = (more, report.pilot_seconds or 0.0)
            if report is not None:
                run.kernels[agent] = run.kernels.get(agent, 0) + report.kernels
                run.vcp[agent] = report.vcp
            if report is not None and report.pilot_seconds and \
                    await self._add_pilot(run, agent, report, fetched):
                bands.append((stripes, report.pilot_seconds))
            elif stripes:
                missing.append(agent)
        if missing:
            self._expect_continuations(run, continuations, 0)   # none: cancelled
            run.pilot = None
            run.progress.events.append(f"whole-image pilot left out: no stripes from "
                                       f"{', '.join(missing)}; tasks profiled one by one"[:300])
            return False
        self._expect_continuations(run, continuations, len(futures))
        pending = [t for t in run.analysis.tasks if t.task_id not in run.progress.done]
        costs = pilot_costs(pending, bands, spp=run.pilot_spp, baseline_spp=baseline)
        for task_id, cost in costs.items():
            run.profiles[task_id] = cost
            run.progress.costs[task_id] = cost.cost
        return bool(costs)

    @staticmethod
    def _expect_continuations(run: _Run, continuations: dict, agents: int) -> None:
        """The pilot's continuations (agent -> (future, its first pass's seconds)), counted
        by the plan as done samples when every agent renders one (the same samples over every
        stripe: a uniform density), and as agent time in flight until each comes."""
        from magarro.agents.pilot_plan import continuation_samples

        extra = continuation_samples(run.baseline.spp, run.pilot_spp) if run.pilot_spp else 0
        if not extra or not agents or len(continuations) != agents:
            for future, _ in continuations.values():
                future.cancel()
            return
        run.continuations = {agent: future for agent, (future, _) in continuations.items()}
        run.continuation_spp = extra
        now = time.monotonic()
        for agent, (future, seconds) in continuations.items():
            row = f"continuation/{agent}"
            run.in_flight[row] = (seconds * extra / run.pilot_spp, now)
            future.add_done_callback(lambda _, row=row: run.in_flight.pop(row, None))

    async def _merge_continuations(self, run: _Run) -> dict | None:
        """The continuations' sums into the pilot, in a thread, once every agent's came whole
        and the allocation (whose thread reads the pilot) is done: by agent, what came; None
        (the pilot untouched) when one failed. Off the end of the work: added there, the two
        full-image adds and their checks took 0.1 s of the loaded Master before the image."""
        futures = dict(run.continuations)
        await asyncio.wait(futures.values())
        came = {a: f.result() for a, f in futures.items()
                if not f.cancelled() and f.exception() is None and f.result() is not None}
        if len(came) != len(futures):
            return None
        if run.allocating is not None:
            await asyncio.wait({run.allocating})

        def merge() -> None:
            for report, sums in came.values():
                run.pilot.add(report.pilot_region, sums)

        run.merge_started = True
        await asyncio.to_thread(merge)
        return came

    async def _add_continuations(self, run: _Run) -> None:
        """Before composing: the continuations' samples count like the pilot's (one weight for
        all) when every agent's came whole and was merged, else none is added. A merge still
        waiting (a work shorter than its continuation) is waited for CONTINUATION_GRACE_S."""
        merging, extra, futures = run.merging, run.continuation_spp, run.continuations
        run.continuations, run.continuation_spp, run.merging = {}, 0, None
        if merging is None or run.pilot is None:
            return
        if not merging.done():
            await asyncio.wait({merging}, timeout=CONTINUATION_GRACE_S)
        if not merging.done() and run.merge_started:
            await asyncio.wait({merging})       # in its thread: it ends, and touched the pilot
        came = merging.result() if merging.done() and not merging.cancelled() \
            and merging.exception() is None else None
        if came is None:
            merging.cancel()
            for f in futures.values():
                f.cancel()
            if run.merge_started and merging.done() and not merging.cancelled() \
                    and merging.exception() is not None:   # the pilot may be half merged
                raise WorkError(f"the pilot's continuation could not be added: "
                                f"{merging.exception()}")
            missing = sorted(a for a, f in futures.items() if not f.done() or f.cancelled()
                             or f.exception() is not None or f.result() is None)
            run.progress.events.append(f"pilot continuation left out: none came from "
                                       f"{', '.join(missing)} in time"[:300])
            return
        for agent, (report, _) in came.items():
            run.continuation_seconds += report.pilot_seconds or 0.0
            run.kernels[agent] = run.kernels.get(agent, 0) + report.kernels
        run.pilot_spp += extra

    async def _add_pilot(self, run: _Run, agent: str, report: ProfileReport,
                         fetched: tuple | None = None) -> bool:
        """The agent's pilot sums (`fetched`: fetch_sums's answer, when already fetched) into
        the work's image (rules samples); a pilot that cannot be used is left out and said (its
        tasks then take the median figures)."""
        from magarro.render.sample_sums import SumsAccumulator

        if report.pilot is None or report.pilot_region is None:
            return False
        sums, problem = fetched or await fetch_sums(self.blobs, report.pilot,
                                                    report.pilot_region, f"pilot of {agent}")
        if problem or report.pilot_spp != run.pilot_spp:
            run.progress.events.append((problem or f"pilot of {agent}: {report.pilot_spp} spp, "
                                        f"not {run.pilot_spp}") + ": left out"[:300])
            for cost in report.costs:
                run.profiles.pop(cost.task_id, None)
            return False
        a = run.analysis
        if run.pilot is None:
            run.pilot = SumsAccumulator(a.image_width, a.image_height)
        run.pilot.add(report.pilot_region, sums)
        return True

    async def _allocate(self, run: _Run) -> None:
        """Rules samples: the samples per task for the budget (rules/sample_allocation). The
        pilot's per-pixel figures in a worker thread (0.17-0.24 CPU s at 640x480, 0.4-0.7 s
        of wall time on the loaded 2 cores: it held the Master's event loop, between the
        pilot and the first award, with both agents idle)."""
        from magarro.agents.sample_plan import render_budget, task_figures
        from magarro.rules.sample_allocation import allocate, level_budget

        work, a = run.work, run.analysis
        started = time.perf_counter()
        pending = [t for t in a.tasks if t.task_id not in run.progress.done]
        if not pending:
            return
        figures = await asyncio.to_thread(
            task_figures, pending, dict(run.profiles),
            run.pilot.data if run.pilot is not None else None, pilot_spp=run.pilot_spp)
        if run.continuation_spp:   # rendering now: done samples of every task the pilot has
            figures = [dataclasses.replace(f, done_spp=run.pilot_done) if f.done_spp else f
                       for f in figures]
        baseline = run.baseline.spp
        budget = None
        if work.time_budget is not None:
            now = time.monotonic()
            budget = max(0.0, render_budget(time_budget=work.time_budget,
                                            end_seconds=self._end_seconds(run),
                                            elapsed=time.perf_counter() - run.started,
                                            agents=max(1, len(run.agents)))
                         - sum(max(0.0, s - (now - since)) for s, since in run.in_flight.values()))
        elif work.target_error is None:
            budget = level_budget(work.optimisation.value, figures, baseline)
        run.figures = {f.task_id: f for f in figures}
        run.allocation = allocate(figures, baseline_spp=baseline, budget_seconds=budget,
                                  target_error=work.target_error)
        run.timeline.phase("allocation", started)
        log.info("work=%s samples allocated: budget %s s, estimated relMSE %.5f (uniform %.5f)",
                 work.work_id, f"{budget:.2f}" if budget is not None else "-",
                 run.allocation.estimated_error, run.allocation.uniform_error)

    async def _allocated(self, run: _Run) -> bool:
        """Waits for the work's allocation (rules samples); False, and the work stopped
        (`run.fatal`), when it failed."""
        if run.allocating is None:
            return True
        try:
            await asyncio.shield(run.allocating)
        except asyncio.CancelledError:
            raise
        except Exception as error:  # noqa: BLE001 (the work cannot go on without it)
            log.exception("work=%s sample allocation failed", run.work.work_id)
            run.fatal = run.fatal or f"the sample allocation failed: {error}"[:2000]
            run.changed.set()
            return False
        return True

    def _announcement(self, run: _Run, profile: tuple[str, ...]) -> WorkAnnouncement:
        from magarro.agents.pilot_plan import pilot_samples

        a, baseline = run.analysis, run.baseline
        run.pilot_spp = run.pilot_spp or pilot_samples(baseline.spp)
        return WorkAnnouncement(
            work_id=run.work.work_id, scene=run.work.scene, image_width=a.image_width,
            image_height=a.image_height, baseline=baseline,
            optimisation=run.work.optimisation, profile=profile,
            # the outlines without their cost maps (the Master's own: they would only fill it)
            tasks=tuple(msgspec.structs.replace(t, cost_map=None) for t in a.tasks),
            variant=run.work.variant, pilot_spp=run.pilot_spp)

    # -- auctions ------------------------------------------------------------------------------

    async def _auction_until_done(self, run: _Run) -> None:
        progress = run.progress
        rounds: set[asyncio.Task] = set()
        seen_version, alone_since = -1, None
        while True:
            if not progress.open:
                await self._top_up(run)
            if progress.finished:
                break
            if run.fatal:
                for task in rounds:
                    task.cancel()
                raise WorkError(run.fatal)
            control = self.queue.control_of(run.work.work_id)
            if control.cancelled:
                await self._drop(run, "the work was cancelled")
                raise WorkCancelled(f"work {run.work.work_id} was cancelled")
            verdict = progress.failure()
            if verdict is not None:
                for task in rounds:
                    task.cancel()
                raise WorkError(verdict.message, task_id=verdict.task_id)
            now = time.time()
            for task_id in progress.overdue(now):
                agent = progress.assigned[task_id].agent
                await self._give_back(run, task_id, agent, TaskEnd.TIMED_OUT,
                                      "no result before its deadline")
            if self.directory.version != seen_version:  # the DF changed (an event, no period)
                seen_version = self.directory.version
                await self._check_liveness(run)
            excluded = self._excluded(run)
            idle = [] if control.paused else self._idle_for(run)
            if idle and progress.open:
                run.bidding.update(idle)
                round_task = asyncio.ensure_future(self._round(run, idle))
                rounds.add(round_task)
                round_task.add_done_callback(rounds.discard)
            usable = [a for a in run.agents - excluded if progress.ledger.may_bid(a)]
            if not usable and progress.open:
                alone_since = alone_since or time.monotonic()
                run.waiting_for = self._waiting_in_round(run)
                patient = not eligibility.is_empty(run.work.requires)  # a matching agent may join
                if not patient and time.monotonic() - alone_since > NO_AGENT_PATIENCE_S:
                    raise WorkError(f"{len(progress.open)} tasks open and no render agent left "
                                    "that may bid", failures=())
            else:
                alone_since, run.waiting_for = None, ""
            await self._refresh_preview(run)
            run.changed.clear()
            try:  # until an event, or the next deadline (agents/master_wake.py): no tick
                await asyncio.wait_for(run.changed.wait(), timeout=run_wake(
                    run, isolated=self.failures.isolated(), previews=bool(self.queue.subscriptions),
                    patience_until=alone_since and alone_since + NO_AGENT_PATIENCE_S))
            except TimeoutError:
                pass

    async def _top_up(self, run: _Run) -> int:
        """Rules samples with `--time`: a top-up pass (agents/top_up) for each agent that is
        free with no task open, while the deadline leaves time for one; the passes added."""
        from magarro.agents.sample_plan import AGENT_EFFICIENCY, wall_left
        from magarro.agents.top_up import choose_top_up, measured_figures

        work, progress = run.work, run.progress
        if not (run.by_samples and run.figures and work.time_budget is not None
                and work.target_error is None) or progress.open:
            return 0
        control = self.queue.control_of(work.work_id)
        if control.paused or control.cancelled or run.fatal:
            return 0
        idle = self._free_for_top_up(run)
        if not idle:
            return 0
        left = AGENT_EFFICIENCY * wall_left(time_budget=work.time_budget,
                                            end_seconds=self._end_seconds(run),
                                            elapsed=time.perf_counter() - run.started)
        so_far = self._spp_so_far(run)
        passes = {}
        for row in progress.complexity:
            task_id, k = split_row_id(row)
            passes[task_id] = max(passes.get(task_id, 0), k)
        added = 0
        # each task at its own measured speed (agents/top_up.TASK_SPEED_PRIOR_S)
        figures = measured_figures(run.figures, run.task_measured, speed=_speed(run),
                                   rendering={split_row_id(r)[0] for r in progress.assigned})
        for _ in idle:
            choice = choose_top_up(figures, so_far, seconds_left=left, speed=1.0,
                                   baseline_spp=run.baseline.spp)
            if choice is None:
                break
            k = passes.get(choice.task_id, 0) + 1
            created = await self._bb(BbAddPass(id_work=work.work_id, id_task=choice.task_id,
                                               pass_index=k), run)
            if not created.ok:
                progress.events.append(f"top-up pass {k} of {choice.task_id} not added: "
                                       f"{created.kind} {created.reason}"[:300])
                break
            row = pass_row_id(choice.task_id, k)
            passes[choice.task_id] = k
            progress.complexity[row] = progress.complexity[choice.task_id]
            run.top_ups[row] = choice.spp
            progress.costs[row] = choice.seconds   # its cfp's t_est: bids and the deadline
            so_far[choice.task_id] = so_far.get(choice.task_id, 0) + choice.spp
            added += 1
            log.info("work=%s top-up %s: %d spp, %.2f s predicted, %.2f s left",
                     work.work_id, row, choice.spp, choice.seconds, left)
        return added

    def _end_seconds(self, run: _Run) -> float:
        """The wall seconds this Master expects from the last result to the image shipped, for
        an image of this size: what its last works took per pixel (the end is EXR and PNG
        encoding and uploads: it scales with the pixels), else END_PER_PIXEL_S, times the
        slowdown the agents' tasks measured (the machine's load slows the end as much: 2.4 s
        against 0.9 s at a load average of 10 on 2 cores)."""
        pixels = run.analysis.image_width * run.analysis.image_height
        rate = self.end_rate if self.end_rate is not None else END_PER_PIXEL_S
        return (END_FIXED_S + rate * pixels) * max(1.0, _speed(run))

    def _learn_end(self, run: _Run, seconds: float) -> None:
        pixels = max(1, run.analysis.image_width * run.analysis.image_height)
        rate = max(0.0, seconds / max(1.0, _speed(run)) - END_FIXED_S) / pixels
        self.end_rate = rate if self.end_rate is None else (self.end_rate + rate) / 2

    def _free_for_top_up(self, run: _Run) -> list[str]:
        """The run's free agents when no other run has tasks open for them (works of the
        queue come before another pass of this one)."""
        runs = list(self.runs.values())
        for r in runs:
            control = self.queue.control_of(r.work.work_id)
            if r is not run and r.progress.open and not (control.paused or control.cancelled):
                return []
        busy = set().union(*(r.progress.busy_agents() | r.bidding for r in runs))
        now = time.monotonic()
        return sorted(a for a in run.agents - busy - self._excluded(run)
                      if run.progress.ledger.may_bid(a) and run.resting.get(a, 0.0) <= now)

    @staticmethod
    def _spp_so_far(run: _Run) -> dict[str, int]:
        """Samples per pixel of each task in the image or on its way: the pilot's and every pass
        done or assigned."""
        so_far = {t: (run.pilot_done if t in run.profiles else 0) for t in run.figures}
        live = set(run.progress.done) | set(run.progress.assigned)
        for row, spp in run.row_spp.items():
            task_id = split_row_id(row)[0]
            if row in live and task_id in so_far:
                so_far[task_id] += spp
        return so_far

    def _idle_for(self, run: _Run) -> list[str]:
        """The free agents this run may call now: free in every run of the Master, shared
        by priority among the runs (`magarro.agents.work_queue.share_agents`)."""
        runs = list(self.runs.values())
        busy = set().union(*(r.progress.busy_agents() | r.bidding for r in runs))
        free = set().union(*(r.agents for r in runs)) - busy
        demands = []
        for r in runs:
            control = self.queue.control_of(r.work.work_id)
            demands.append(Demand(
                run_id=r.work.work_id, priority=control.priority, order=control.order,
                frame_index=control.frame_index, open_tasks=len(r.progress.open),
                paused=control.paused or control.cancelled,
                eligible=frozenset(a for a in r.agents - self._excluded(r)
                                   if r.progress.ledger.may_bid(a))))
        now = time.monotonic()
        return [a for a in share_agents(demands, free).get(run.work.work_id, [])
                if run.resting.get(a, 0.0) <= now]

    async def _drop(self, run: _Run, reason: str) -> None:
        """A cancelled run: its assigned tasks released on the Blackboard; their tiles, when
        they come, are dropped, and their agents count as free at once."""
        for task_id in list(run.progress.assigned):
            await self._bb(BbRelease(id_work=run.work.work_id, id_task=task_id, reason=reason))
        run.progress.events.append(reason)

    async def _round(self, run: _Run, idle: list[str]) -> None:
        progress = run.progress
        open_tasks = tuple(progress.auction_inputs())
        run.rounds += 1
        try:
            outcome = await self.contract_net(
                idle, CallForBids(work_id=run.work.work_id, tasks=open_tasks[:256]),
                ontology=RENDERING, deadline=BID_DEADLINE_S, result_timeout=RESULT_TIMEOUT_S,
                evaluate=lambda proposals: self._evaluate(run, idle, proposals),
                on_result=lambda incoming: self._on_result(run, incoming))
        except Exception:  # noqa: BLE001 (a broken round must not stop the work)
            log.exception("work=%s auction round failed", run.work.work_id)
            run.bidding.difference_update(idle)
            run.changed.set()
            return
        # Refusals (busy with another work's tile, scene not there) would come back at once:
        # without a rest, a run whose agents all refuse sends thousands of cfps a minute.
        for agent in (*outcome.refused, *outcome.not_understood, *outcome.silent):
            run.resting[agent] = time.monotonic() + REFUSED_REST_S
        for agent in outcome.unfinished:
            task_id = progress.task_of(agent)
            if task_id:
                await self._give_back(run, task_id, agent, TaskEnd.TIMED_OUT, "no result")
        run.changed.set()

    async def _evaluate(self, run: _Run, idle: list[str], proposals) -> dict[str, RenderTask]:
        progress = run.progress
        control = self.queue.control_of(run.work.work_id)
        if control.paused or control.cancelled:   # no new awards: every bid is rejected
            proposals = ()
        if not await self._allocated(run):   # awards carry the allocation's samples
            proposals = ()
        bids = {p.sender: p.content for p in proposals
                if isinstance(p.content, Bid) and p.content.work_id == run.work.work_id}
        result = auction.resolve(progress.auction_inputs(), bids, progress.ledger, progress.history)
        awarded: dict[str, RenderTask] = {}
        outlines = {t.task_id: t for t in run.analysis.tasks}
        chosen = []
        for award in result.awards:
            if award.task_id not in progress.open:  # taken by a round that ran meanwhile
                continue
            # Awarded in the model (so that a concurrent round does not award the same task),
            # then journalled, the round's writes side by side: each is a round trip through
            # the XMPP server.
            chosen.append((award, progress.award(award.task_id, award.agent,
                                                 bids[award.agent].estimate(award.task_id))))
        outcomes = await asyncio.gather(*(self._bb(write, run) for _, write in chosen))
        for (award, _), assigned in zip(chosen, outcomes):
            if not assigned.ok:
                progress.withdraw(award.task_id, award.agent)
                progress.events.append(f"{award.task_id}: the Blackboard refused to assign it "
                                       f"to {award.agent}: {assigned.kind} {assigned.content}"[:300])
                continue
            task_id, pass_index = split_row_id(award.task_id)
            awarded[award.agent] = self._render_task(run, outlines[task_id], pass_index)
            run.timeline.begin(award.agent, "task", label=award.task_id)
        run.bidding.difference_update(idle)
        run.changed.set()
        return awarded

    def _render_task(self, run: _Run, outline, pass_index: int = 0) -> RenderTask:
        from magarro.agents.sample_plan import sample_map_for

        a, work = run.analysis, run.work
        row = pass_row_id(outline.task_id, pass_index)
        attempt = run.progress.attempts.get(row, 1)
        # Stable across processes and restarts (unlike hash()); a new seed per attempt and pass.
        key = f"{work.work_id}/{outline.task_id}/{attempt}" if pass_index == 0 else \
            f"{work.work_id}/{outline.task_id}/p{pass_index}/{attempt}"
        seed = int.from_bytes(hashlib.sha256(key.encode()).digest()[:4], "little")
        spp = self._samples_to_render(run, row)
        return RenderTask(
            work_id=work.work_id, task_id=outline.task_id, scene=work.scene,
            image_width=a.image_width, image_height=a.image_height, rect=outline.rect,
            complexity=outline.complexity, neighbour_difference=outline.neighbour_difference,
            baseline=run.baseline, optimisation=work.optimisation, seed=seed, variant=work.variant,
            spp=spp, sample_weight=_sample_weight(run, spp),
            sample_map=sample_map_for(run.figures.get(outline.task_id), spp) if spp else None,
            pass_index=pass_index)

    def _samples_to_render(self, run: _Run, row: str) -> int | None:
        """Rules samples: the allocation less the pilot's samples already in the image; with
        `--time`, planned again at each award from the time left (agents/sample_plan); a
        top-up pass, its own samples (`_top_up`)."""
        from magarro.agents.sample_plan import samples_now, wall_left

        if not run.by_samples or run.allocation is None:
            return None
        task_id = split_row_id(row)[0]
        if row in run.top_ups:
            spp = run.top_ups[row]
            figure = run.figures.get(task_id)
            if figure is not None:
                run.in_flight[row] = (figure.cost * figure.pixels * spp, time.monotonic())
            run.row_spp[row] = spp
            run.planned_s[row] = (run.in_flight.get(row, (0.0,))[0],
                                  run.progress.costs.get(row, 0.0))
            return spp
        total = run.allocation.spp.get(task_id)
        if total is None:
            return None
        figure = run.figures.get(task_id)
        if run.work.time_budget is not None and figure is not None:
            now = time.monotonic()
            busy = sum(max(0.0, predicted * _speed(run) - (now - since))
                       for t, (predicted, since) in run.in_flight.items() if t != row)
            total = samples_now(
                run.figures, run.allocation.spp, task_id, open_ids=list(run.progress.open),
                busy_seconds=busy,
                wall_left=max(0.0, wall_left(time_budget=run.work.time_budget,
                                             end_seconds=self._end_seconds(run),
                                             elapsed=time.perf_counter() - run.started)
                              - (ENDGAME_S if run.work.target_error is None else 0.0)),
                agents=max(1, len(run.agents)), speed=_speed(run),
                baseline_spp=run.baseline.spp)
            if run.work.target_error is not None:
                total = min(total, run.allocation.spp[task_id])
            log.info("work=%s task=%s planned %d spp: open %d, busy %.2f s, speed %.3f",
                     run.work.work_id, task_id, total, len(run.progress.open), busy, _speed(run))
        done = run.pilot_done if task_id in run.profiles else 0
        spp = max(1, min(total - done, 1 << 20))
        if figure is not None:
            run.in_flight[row] = (figure.cost * figure.pixels * spp, time.monotonic())
            run.planned_s[row] = (run.in_flight[row][0], run.in_flight[row][0] * _speed(run))
        run.row_spp[row] = spp
        return spp

    async def _on_result(self, run: _Run, incoming: Incoming) -> None:
        agent, progress = incoming.sender, run.progress
        if self.queue.control_of(run.work.work_id).cancelled or run.work.work_id not in self.runs:
            progress.events.append(f"result of {agent} dropped: the work was cancelled")
            run.changed.set()
            return
        match incoming.content:
            case TileResult() as tile if not self.admission.admitted(agent):
                await self._give_back(run, tile.row_id, agent, TaskEnd.FAILED,
                                      "its agent is no longer admitted: tile refused")
            case TileResult() as tile if tile.work_id == run.work.work_id:
                pixels, problem = await fetch_tile(self.blobs, tile)
                if problem:
                    await self._give_back(run, tile.row_id, agent, TaskEnd.FAILED, problem)
                elif (done := progress.finish(tile.row_id, agent, tile, tile.t_real,
                                              tile.t_est)) is not None:
                    run.pixels[tile.row_id] = pixels
                    run.timeline.task_done(agent, tile.row_id, tile.t_real)
                    planned = run.in_flight.pop(tile.row_id, None)
                    if planned is not None and planned[0] > 0:
                        run.measured.append((tile.t_real, planned[0]))
                        base = split_row_id(tile.row_id)[0]
                        real, predicted = run.task_measured.get(base, (0.0, 0.0))
                        run.task_measured[base] = (real + tile.t_real, predicted + planned[0])
                    run.kernels[agent] = run.kernels.get(agent, 0) + tile.kernels
                    run.preview_clock.tile_arrived()
                    log.info("work=%s task=%s done by %s in %.2fs", run.work.work_id,
                             tile.row_id, agent, tile.t_real)
                    # The agent is free: the next award need not wait for the journal's
                    # round trip (the Blackboard's request through the XMPP server and its
                    # SQLite write); the work's last result wakes the loop once journalled.
                    if not progress.finished:
                        run.changed.set()
                    await self._bb(done, run)   # the one path of T_real to the Blackboard
            case TaskFailed() as failed if failed.work_id == run.work.work_id:
                # A task-failed names the task, not its pass: the pass is the one it holds.
                row = progress.task_of(agent)
                if row is None or split_row_id(row)[0] != failed.task_id:
                    row = failed.task_id
                await self._give_back(run, row, agent, TaskEnd.FAILED,
                                      f"{failed.kind.value}: {failed.detail}"[:300])
            case _:
                task_id = progress.task_of(agent)
                if task_id:
                    await self._give_back(run, task_id, agent, TaskEnd.FAILED,
                                          f"unreadable result: {incoming.message.performative}")
        run.changed.set()

    async def _refresh_preview(self, run: _Run) -> None:
        """A new preview (`run.preview`, shown by the dashboard through work-status) once tiles
        arrived since the last, at most every `PREVIEW_INTERVAL_S`, while anyone subscribes to
        the queue (a `magarro render` has no one to show it to); a failed one is only logged:
        the preview is a view, the work does not depend on it."""
        if not self.queue.subscriptions or not run.preview_clock.due(time.monotonic()):
            return
        try:
            png = await asyncio.to_thread(preview_png, run.analysis, dict(run.progress.done),
                                          dict(run.pixels))
            run.preview = await self.blobs.upload(self.services.repository_url, png)
            self.queue.changed.set()
        except (BlobError, ValueError, OSError) as error:
            log.warning("work=%s preview not updated: %s", run.work.work_id, error)

    async def _give_back(self, run: _Run, task_id: str, agent: str, outcome: TaskEnd,
                         reason: str) -> None:
        run.in_flight.pop(task_id, None)
        run.timeline.end(agent, "task", label=task_id, outcome=outcome.value)
        if (release := run.progress.give_back(task_id, agent, outcome, reason)) is not None:
            log.warning("work=%s task=%s %s on %s: %s", run.work.work_id, task_id,
                        outcome.value, agent, reason)
            if outcome in (TaskEnd.FAILED, TaskEnd.TIMED_OUT):  # a vanished agent is not blamed
                decided = self.failures.task_failed(agent, run.work.work_id)
                await asyncio.to_thread(self.failures.save)
                if decided:
                    log.warning("work=%s %s", run.work.work_id, decided)
                    run.progress.events.append(decided)
            await self._bb(release, run)
            if outcome is TaskEnd.FAILED and not run.fatal:
                run.fatal = self._storage_full()  # a tile the Repository could not store
        if outcome is TaskEnd.VANISHED:
            run.agents.discard(agent)
            run.departed.add(agent)
        run.changed.set()

    async def _check_liveness(self, run: _Run) -> None:
        """Agents that left the DF (process died: the AMS saw it, or their lease expired) give
        their task back; new agents that joined take part in the next rounds."""
        present = set(await self.render_agents())
        if not present and run.agents:
            return  # the DF did not answer: no verdict from silence
        for task_id, assignment in list(run.progress.assigned.items()):
            if assignment.agent not in present:
                await self._give_back(run, task_id, assignment.agent, TaskEnd.VANISHED,
                                      "left the platform")
        for agent in run.agents - present:
            run.agents.discard(agent)
            run.departed.add(agent)
        # New agents, and agents that left and came back (a hang that ended, a reconnect),
        # of those this work may be offered to (its requirement, cut-offs, isolation).
        candidates = (present - run.agents - run.announced) | (present & run.departed)
        joined = candidates & set(self._offered(run, present)) if candidates else set()
        run.departed -= joined
        run.announced.update(joined)
        if joined:
            await asyncio.gather(*(self._join(run, a) for a in sorted(joined)))

    def _waiting_in_round(self, run: _Run) -> str:
        """Why no agent of the run may bid: the eligibility line, or the credits' verdict."""
        why = eligibility.waiting_for(self.capabilities, run.work.requires,
                                      cut_off=self.failures.cut_off(run.work.work_id),
                                      isolated=self.failures.isolated())
        return why or "no agent left that may bid (too many failures)"

    async def _join(self, run: _Run, agent: str) -> None:
        outcome = await self.request(agent, self._announcement(run, ()), ontology=RENDERING,
                                     timeout=ANNOUNCE_TIMEOUT_S, agree_timeout=self.agree_timeout)
        if outcome.ok and isinstance(outcome.content, ProfileReport):
            again = agent in run.took_part
            run.agents.add(agent)
            run.took_part.add(agent)
            run.vcp[agent] = outcome.content.vcp
            run.progress.events.append(f"{agent} {'came back to' if again else 'joined'} the work")


def _keep_first_analysis(saved: Path, analysis: Analysis) -> Analysis:
    """Saves the work's analysis unless one was saved meanwhile; the one kept. Created by a
    hard link of a complete temporary file, so it is never seen half written, and never
    replaced: the Blackboard's tasks were created from the first."""
    saved.parent.mkdir(parents=True, exist_ok=True)
    part = saved.with_name(f".{saved.name}.{uuid.uuid4().hex[:8]}.part")
    part.write_text(RENDERING_TERMS.encode(analysis))
    try:
        os.link(part, saved)
    except FileExistsError:
        kept = RENDERING_TERMS.decode(saved.read_text())
        if isinstance(kept, Analysis):
            log.info("work=%s: an analysis was saved meanwhile; using it", analysis.work_id)
            return kept
        os.replace(part, saved)
    finally:
        part.unlink(missing_ok=True)
    return analysis
