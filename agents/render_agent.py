"""The Render agent: profiles, bids for and renders the tasks of a work (paper, "Render agents").

Role (steps 1, 5 and 6 of the paper's workflow, its Figure 2; docs/architecture.md walks it):

- joins the platform (`magarro.platform.membership.join`): AMS get-description and register,
  directed presence to the AMS, a `render` service at the DF (protocols fipa-contract-net and
  fipa-request, ontology magarro-rendering; its properties advertise the agent's capabilities,
  variant, cores, memory and tags, `magarro.agents.eligibility`, kept true by `advertise`) with
  a lease renewed at half its length, and a
  heartbeat (AMS modify) every `heartbeat` seconds; the Blackboard and the Repository are found
  in the AMS's platform description (asked again when it does not name them yet);
- fipa-request responder, `work-announcement`: agree at once, then fetch the scene from the
  Repository (digest checked), load it in a worker thread, run the pilot pass of each task it
  is asked to profile (the announcement's `pilot-spp`, 2% of the baseline samples, at least 2:
  `magarro.render.pilot`), write each cost (reference seconds) to the Blackboard
  (`bb-write-estimate`) and inform a `profile-report` with the pilot's sums; failure with a
  magarro-error whose reason starts with the failure kind (`digest-mismatch: ...`,
  `scene-unavailable: ...`);
- fipa-contract-net responder: a `call-for-bids` gets refuse (busy, scene not loaded) or a
  `bid` for up to 3 tasks, most complex first (`magarro.agents.bidding`); accept-proposal with a
  `render-task`: render the samples it names (rules `samples`: `tile_plan.plan_samples`) or
  choose Rl, Ls, Ibs with the agent's fuzzy rules minus what the task does not need (rules
  `paper`: `magarro.agents.tile_plan`), render the task grown by its band in a worker thread,
  store its sample sums (`.npy`) in the Repository, adapt V_cp, inform a `tile-result` (with
  T_real: the Master journals it to the Blackboard once it accepted the tile); any error is a
  failure with a `task-failed`, and a tile with NaN or Inf is never shipped (kind
  nonfinite-pixels). reject-proposal: nothing to do.

The T_est of a tile-result is this agent's estimate for what it rendered: the bid's estimate
(at the baseline settings) scaled by the samples and pixels actually rendered; V_cp adapts on
T_real against it (`magarro.agents.adaptation`, log space, k = 0.1).

State owned: V_cp; the loaded scenes (by blob SHA-256, the last `MAX_SCENES`); the works it
profiled (announcement, own costs); at most one task rendering, or one unanswered proposal,
at a time (then cfps are refused).
"""

from __future__ import annotations

import asyncio
import dataclasses
import functools
import logging
import time
from concurrent.futures import ThreadPoolExecutor
from collections import OrderedDict
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import aiohttp
from msgspec.structs import replace

from magarro.agents.adaptation import update_vcp
from magarro.agents.bidding import decide_bid, profile_spp, profiled_cost
from magarro.agents.blob_store import BlobClient, BlobError
from magarro.agents.eligibility import properties_of
from magarro.agents.scene_cache import SceneCache, SceneUnavailable
from magarro.agents.service_directory import ServiceDirectory, ServiceUnavailable
from magarro.agents.tile_plan import TilePlan, baseline_spec, plan_samples, plan_tile
from magarro.ontology.agent_management import (
    Done, Modify, ServiceDescription,
)
from magarro.ontology.blackboard import ONTOLOGY_NAME as BLACKBOARD, BbWriteEstimate
from magarro.ontology.errors import ERROR_ONTOLOGY, error_content
from magarro.ontology.rendering import (
    ONTOLOGY_NAME as RENDERING, BlobRef, CallForBids, Capabilities, FailureKind, PrepareScene,
    ProfileReport, RenderTask, TaskCost, TaskFailed, TileResult, WorkAnnouncement,
)
from magarro.platform.activities import run_once
from magarro.platform.agent import FipaAgent
from magarro.platform.membership import Membership, MembershipError, ask, join
from magarro.platform.interaction import Incoming, Reply, agree, failure, inform, propose, refuse
from magarro.platform.protocols import contract_net, request

MAX_SCENES = 2
MAX_WORKS = 16
PENDING_GRACE = 10.0   # seconds after a cfp's reply-by that an unanswered proposal still binds
SERVICE_TYPE = "render"


class RenderFailure(Exception):
    def __init__(self, kind: FailureKind, detail: str) -> None:
        super().__init__(f"{kind.value}: {detail}")
        self.kind = kind
        self.detail = detail[:4000]


@dataclass
class TakenWork:
    """A work this agent was announced and profiled: what it knows of each task."""

    announcement: WorkAnnouncement
    costs: dict[str, float] = field(default_factory=dict)   # own profiled costs (reference s)
    bids: dict[str, float] = field(default_factory=dict)    # T_est this agent bid, by task

    @property
    def scene_sha256(self) -> str:
        return self.announcement.scene.sha256


def expected_seconds(t_est: float, *, baseline_spp: int, spp: int, rect_px: int,
                     tile_px: int) -> float:
    """The bid's T_est (baseline samples over the task's rectangle) scaled to what was rendered:
    the chosen samples over the rectangle grown by its band."""
    return t_est * (spp / baseline_spp) * (tile_px / max(rect_px, 1))


def _pixel_counts(sample_map, rect):
    """The task's sample map as samples of each pixel of `rect`, in the pixel kernel's order."""
    import numpy as np

    from magarro.render.sample_map import expand

    counts = np.asarray(sample_map.counts, dtype=np.int64).reshape(sample_map.rows,
                                                                    sample_map.columns)
    return expand(counts, rect, sample_map.block)


class RenderAgent(FipaAgent):
    """`RenderAgent(jid, password, ams="ams@host", vcp=..., expert=Expert.from_file(),
    work_dir=folder)`; `await agent.joined` after `start()` (the platform description, or the
    MembershipError that kept it out)."""

    def __init__(self, jid: str, password: str, *, ams: str, vcp: float, expert,
                 work_dir: Path, lease: float = 60.0, heartbeat: float = 2.0,
                 threads: int | None = None, token: str | None = None,
                 capabilities: Capabilities | None = None, **kwargs) -> None:
        super().__init__(jid, password, **kwargs)
        self.token = token  # the farm's join token, presented to the AMS (admission)
        self.vcp = float(vcp)
        self.expert = expert
        self.work_dir = Path(work_dir)
        self.lease = lease
        self.threads = threads
        self.ams = ams
        self.heartbeat = heartbeat
        self.capabilities = capabilities
        self.service = self._service(capabilities)
        self.membership: Membership | None = None
        self.directory: ServiceDirectory | None = None   # the platform's services, once joined
        self.kernels: dict[str, int] = {}      # kernels built by prepare-scene, not yet reported
        self.works: OrderedDict[str, TakenWork] = OrderedDict()
        self.rendering: tuple[str, str] | None = None           # (work, task) being rendered
        self.pending_until = 0.0                                 # monotonic end of a proposal
        # Mitsuba calls one at a time: with works of the queue running at once, a scene loading
        # (its parser sets the process-wide file resolver) beside a render crashed the agent
        # process (general protection fault in a drjit thread).
        self.mitsuba = asyncio.Lock()
        # ... and all on one thread: drjit's kernels bake in the thread's state, so the first
        # render of a new scene on a worker thread that had rendered another compiled one more
        # uniform kernel (asyncio.to_thread picks any pool thread: a prepare-scene on one, the
        # pilot on another built a third kernel with drjit's disk cache empty).
        self._mitsuba_thread = ThreadPoolExecutor(max_workers=1, thread_name_prefix="mitsuba")
        self._http: aiohttp.ClientSession | None = None
        self.scenes: SceneCache | None = None   # the loaded scenes, made with the HTTP session
        self._blobs: BlobClient | None = None
        self.joined: asyncio.Future = asyncio.get_event_loop().create_future()
        self.log = logging.getLogger(f"magarro.agent.{self.jid.user}")

    def _service(self, capabilities: Capabilities | None) -> ServiceDescription:
        return ServiceDescription(name=f"render-{self.jid.user}", type=SERVICE_TYPE,
                                  protocols=(contract_net.NAME, request.NAME),
                                  ontologies=(RENDERING,),
                                  properties=properties_of(capabilities) if capabilities else ())

    async def advertise(self, capabilities: Capabilities) -> None:
        """Keeps the DF entry true when what this agent can do changes: a DF modify now, and
        the lease renewals (and a registration after the DF dropped us) carry the new entry."""
        self.capabilities = capabilities
        self.service = self._service(capabilities)
        membership = self.membership
        if membership is None or membership.entry is None:
            return  # not joined yet: the join registers the new service
        entry = replace(membership.entry, services=(self.service,))
        done = await ask(self, membership.df, Modify(description=entry))
        membership.entry = done.description if isinstance(done, Done) and done.description \
            else entry

    # -- wiring -----------------------------------------------------------------------------

    async def setup(self) -> None:
        # No total limit (a scene with its meshes may be large); a stalled read fails.
        self._http = aiohttp.ClientSession(timeout=aiohttp.ClientTimeout(
            total=None, sock_connect=10, sock_read=60))
        self._blobs = BlobClient(self._http)
        self.scenes = SceneCache(self._blobs, mitsuba=self.mitsuba, keep=MAX_SCENES,
                                 cache_dir=self.work_dir, log=self.log)
        self.serve_requests(RENDERING, self._on_request)
        self.serve_contract_net(RENDERING, self._on_cfp, self._on_accept, self._on_reject)
        run_once(self, self._join)

    async def _join(self) -> None:
        try:
            self.membership = await join(self, self.ams, services=(self.service,),
                                         lease=self.lease, heartbeat=self.heartbeat,
                                         token=self.token)
        except Exception as error:  # noqa: BLE001 (told to whoever waits on `joined`)
            self.log.error("could not join the platform: %s", error)
            if not self.joined.done():
                self.joined.set_exception(
                    error if isinstance(error, MembershipError) else MembershipError(str(error)))
            return
        self.directory = ServiceDirectory(self, self.ams, self.membership.platform)
        self.log.info("joined the platform: df=%s services=%s", self.membership.df,
                      [s.type for s in self.membership.platform.services])
        if not self.joined.done():
            self.joined.set_result(self.membership.platform)

    async def _on_mitsuba_thread(self, fn, *args, **kwargs):
        """`fn(*args, **kwargs)` on the agent's one Mitsuba thread (see `_mitsuba_thread`)."""
        return await asyncio.get_running_loop().run_in_executor(
            self._mitsuba_thread, functools.partial(fn, *args, **kwargs))

    async def stop(self) -> None:
        """Leaves the platform (DF and AMS deregister, when they answer), then disconnects."""
        if self.membership is not None and self.is_alive():
            membership, self.membership = self.membership, None
            try:
                await asyncio.wait_for(membership.leave(), 3.0)
            except (MembershipError, asyncio.TimeoutError) as error:
                self.log.info("leaving the platform: %s", error)
        await super().stop()
        self._mitsuba_thread.shutdown(wait=False)
        if self._http is not None:
            await self._http.close()
            self._http = None

    async def address_of(self, service_type: str) -> str | None:
        """A platform service's address (`magarro.agents.service_directory`)."""
        if self.directory is None:
            raise MembershipError("not joined to the platform")
        return await self.directory.address_of(service_type)

    @property
    def busy(self) -> bool:
        return self.rendering is not None or time.monotonic() < self.pending_until

    # -- work-announcement: fetch, load, profile ------------------------------------------------

    async def _on_request(self, incoming: Incoming) -> Reply:
        match incoming.content:
            case WorkAnnouncement() as announcement:
                return agree(then=lambda: self._take_work(announcement))
            case PrepareScene() as prepare:
                return agree(then=lambda: self._prepare(prepare))
            case other:
                return refuse(error_content(f"{type(other).__name__} is not a "
                                            "work-announcement"), ontology=ERROR_ONTOLOGY)

    async def _prepare(self, prepare: PrepareScene) -> Reply:
        """Load the scene and build its two kernels (`build_kernels`) ahead of the work; with
        `pilot_parts`, render this agent's stripes of the work's pilot too (beside the
        analysis), in one pass."""
        from magarro.agents.pilot_plan import pilot_samples, pilot_stripes
        from magarro.render.pixel_kernel import build_kernels

        try:
            scene = await self._scene(prepare.scene)
            baseline = scene.baseline.overridden(max_depth=prepare.max_depth,
                                                 rr_depth=prepare.rr_depth)

            def build() -> int:
                return build_kernels(scene, max_depth=baseline.max_depth,
                                     rr_depth=baseline.rr_depth)

            stripes = pilot_stripes(prepare.pilot_index, prepare.pilot_parts, scene.width,
                                    scene.height) if prepare.pilot_parts else ()
            if stripes:
                from magarro.render.pilot import stripes_pass

                # stripes_pass warms (builds) both kernels itself: counted in pilot.kernels
                spp = prepare.pilot_spp or pilot_samples(scene.baseline.spp)
                async with self.mitsuba:
                    pilot = await self._on_mitsuba_thread(
                        stripes_pass, scene, prepare.work_id,
                        f"stripes-{prepare.pilot_index}-of-{prepare.pilot_parts}"
                        + (f"-pass{prepare.pilot_pass}" if prepare.pilot_pass else ""), stripes,
                        spp=spp, max_depth=baseline.max_depth, rr_depth=baseline.rr_depth)
                ref = await self._store(await asyncio.to_thread(pilot.to_npy))
                return inform(ProfileReport(
                    work_id=prepare.work_id, vcp=self.vcp, pilot=ref, pilot_spp=spp,
                    pilot_region=pilot.region,
                    pilot_seconds=max(pilot.seconds[0], 1e-9), kernels=pilot.kernels))
            async with self.mitsuba:
                built = await self._on_mitsuba_thread(build)
            self.kernels[prepare.scene.sha256] = self.kernels.get(prepare.scene.sha256, 0) + built
        except RenderFailure as error:
            return failure(error_content(str(error)), ontology=ERROR_ONTOLOGY)
        except Exception as error:  # noqa: BLE001 (a Mitsuba error: the announcement retries)
            detail = f"{FailureKind.RENDER_ERROR.value}: {type(error).__name__}: {error}"
            return failure(error_content(detail), ontology=ERROR_ONTOLOGY)
        return inform(prepare)

    async def _take_work(self, announcement: WorkAnnouncement) -> Reply:
        try:
            scene = await self._scene(announcement.scene)
            if (scene.width, scene.height) != (announcement.image_width,
                                               announcement.image_height):
                raise RenderFailure(FailureKind.SCENE_UNAVAILABLE, f"the scene renders "
                                    f"{scene.width}x{scene.height}, the work is "
                                    f"{announcement.image_width}x{announcement.image_height}")
        except RenderFailure as error:
            self.log.warning("work %s: %s", announcement.work_id, error)
            return failure(error_content(str(error)), ontology=ERROR_ONTOLOGY)
        work = TakenWork(announcement)
        self.works[announcement.work_id] = work
        while len(self.works) > MAX_WORKS:
            self.works.popitem(last=False)
        tasks = {t.task_id: t for t in announcement.tasks}
        baseline = announcement.baseline
        spp = min(announcement.pilot_spp or profile_spp(baseline.spp), baseline.spp)
        depth, rr = baseline.max_depth, baseline.rr_depth
        chosen = [tasks[t] for t in announcement.profile if t in tasks]
        for task_id in set(announcement.profile) - set(tasks):
            self.log.warning("work %s: asked to profile unknown task %s", announcement.work_id,
                             task_id)
        try:
            if chosen:
                async with self.mitsuba:
                    pilot = await self._on_mitsuba_thread(
                        self._pilot, scene, announcement.work_id, chosen, spp, depth, rr)
            else:   # nothing to profile: answered at once, not after the Mitsuba lock (the
                # whole-image pilot's stripes may be rendering) nor drjit's kernel count
                from magarro.render.pilot import Pilot

                pilot = Pilot(seconds=(), fixed_seconds=0.0, region=None, data=None, spp=spp,
                              kernels=0)
        except Exception as error:  # noqa: BLE001 (a Mitsuba error fails the profiling)
            detail = (f"{FailureKind.RENDER_ERROR.value}: pilot pass: {type(error).__name__}: "
                      f"{error}")
            return failure(error_content(detail), ontology=ERROR_ONTOLOGY)
        costs = []
        for outline, seconds in zip(chosen, pilot.seconds):
            cost = profiled_cost(seconds, spp=spp, baseline_spp=baseline.spp,
                                 vcp=self.vcp)
            work.costs[outline.task_id] = cost
            costs.append(TaskCost(task_id=outline.task_id, cost=min(cost, 1e7),
                                  profile_seconds=max(seconds, 1e-9), profile_spp=spp))
        pilot_ref, region = None, None
        if pilot.region is not None:
            try:
                pilot_ref = await self._store(await asyncio.to_thread(pilot.to_npy))
            except RenderFailure as error:
                self.log.warning("work %s: pilot sums not stored (%s): they are not added",
                                 announcement.work_id, error)
            region = pilot.region
        await self._write_estimates(announcement.work_id, costs)
        return inform(ProfileReport(
            work_id=announcement.work_id, costs=tuple(costs), vcp=self.vcp, pilot=pilot_ref,
            pilot_region=region if pilot_ref else None, pilot_spp=spp if pilot_ref else None,
            kernels=pilot.kernels + self.kernels.pop(announcement.scene.sha256, 0)))

    @staticmethod
    def _pilot(scene, work_id: str, outlines, spp: int, max_depth: int, rr_depth: int):
        """The pilot pass of each task (timed, summed; the kernel is compiled on one pixel first,
        untimed, so the times are rendering only)."""
        from magarro.render.pilot import pilot_pass

        rects = [(o.task_id, o.rect) for o in outlines]
        return pilot_pass(scene, work_id, rects, spp=spp,
                          max_depth=max_depth, rr_depth=rr_depth)

    async def _scene(self, ref: BlobRef):
        """The loaded scene of blob `ref` (`magarro.agents.scene_cache`; RenderFailure)."""
        try:
            return await self.scenes.scene(ref)
        except SceneUnavailable as error:
            raise RenderFailure(error.kind, error.detail) from None

    async def _write_estimates(self, work_id: str, costs: list[TaskCost]) -> None:
        try:
            blackboard = await self.address_of("blackboard")
        except MembershipError as error:
            blackboard, reason = None, str(error)
        else:
            reason = "the platform names no blackboard"
        if blackboard is None:
            self.log.warning("work %s: estimates not written: %s", work_id, reason)
            return
        for cost in costs:
            outcome = await self.request(blackboard, BbWriteEstimate(
                id_work=work_id, id_task=cost.task_id, t_est=cost.cost), ontology=BLACKBOARD)
            if not outcome.ok:
                self.log.warning("work %s task %s: bb-write-estimate %s: %s", work_id,
                                 cost.task_id, outcome.kind, outcome.reason or outcome.content)

    # -- contract net: bid, render ------------------------------------------------------------

    async def _on_cfp(self, incoming: Incoming) -> Reply:
        cfp = incoming.content
        if not isinstance(cfp, CallForBids):
            return refuse(error_content(f"{type(cfp).__name__} is not a call-for-bids"),
                          ontology=ERROR_ONTOLOGY)
        # Every work announced here may be bid for: a scene evicted since (works of the queue
        # running at once load more than MAX_SCENES) is loaded again when a task is accepted.
        loaded = set(self.works)
        work = self.works.get(cfp.work_id)
        analyst = {t.task_id: t.cost for t in work.announcement.tasks} if work else {}
        decision = decide_bid(cfp, busy=self.busy, loaded_works=loaded, vcp=self.vcp,
                              own_costs=work.costs if work else {}, analyst_costs=analyst)
        if decision.bid is None:
            return refuse(error_content(decision.refusal), ontology=ERROR_ONTOLOGY)
        for choice in decision.bid.choices:
            if choice.t_est is not None:
                work.bids[choice.task_id] = choice.t_est
        reply_by = incoming.message.reply_by
        left = (reply_by - datetime.now(timezone.utc)).total_seconds() if reply_by else 0.0
        self.pending_until = time.monotonic() + max(left, 0.0) + PENDING_GRACE
        return propose(decision.bid)

    async def _on_reject(self, incoming: Incoming) -> None:
        self.pending_until = 0.0

    async def _on_accept(self, incoming: Incoming) -> Reply:
        task = incoming.content
        self.pending_until = 0.0
        if not isinstance(task, RenderTask):
            return failure(error_content(f"{FailureKind.INTERNAL_ERROR.value}: accept-proposal "
                                         f"carries a {type(task).__name__}, not a render-task"),
                           ontology=ERROR_ONTOLOGY)
        if self.rendering is not None:
            return self._failed(task, None, FailureKind.INTERNAL_ERROR,
                                f"already rendering task {self.rendering[1]} of work "
                                f"{self.rendering[0]}")
        self.rendering = (task.work_id, task.task_id)
        try:
            return await self._render(task)
        finally:
            self.rendering = None

    def _failed(self, task: RenderTask, plan: TilePlan | None, kind: FailureKind,
                detail: str) -> Reply:
        spec = plan.spec if plan else baseline_spec(task, scene_sha256=task.scene.sha256,
                                                    variant=self._variant())
        self.log.warning("work %s task %s failed: %s: %s", task.work_id, task.task_id,
                         kind.value, detail)
        return failure(TaskFailed(work_id=task.work_id, task_id=task.task_id, spec=spec,
                                  kind=kind, detail=detail[:4000]))

    def _variant(self) -> str:
        scene = self.scenes.latest() if self.scenes is not None else None
        return scene.variant if scene is not None else ""

    async def _render(self, task: RenderTask) -> Reply:
        from magarro.render.pixel_kernel import kernels_built

        plan = None
        try:
            scene = await self._scene(task.scene)
            work = self.works.get(task.work_id)
            outline, scene_has_delta = None, True
            if work is not None:
                outline = next((t for t in work.announcement.tasks
                                if t.task_id == task.task_id), None)
                scene_has_delta = any(t.specular_fraction > 0 for t in work.announcement.tasks)
            if task.spp is not None:   # rules `samples`: the Master allocated the samples
                plan = plan_samples(task, outline, scene_sha256=task.scene.sha256,
                                    variant=scene.variant)
            else:
                plan = plan_tile(task, outline, self.expert, scene_sha256=task.scene.sha256,
                                 variant=scene.variant, scene_has_delta=scene_has_delta)
            s = plan.spec
            grown = s.tile

            by_pixel = {"counts": _pixel_counts(s.sample_map, grown)} if s.sample_map else {}

            def render():
                with kernels_built() as built:
                    sums = scene.render_sums([grown], spp=s.spp, seed=s.seed,
                                             max_depth=s.max_depth, rr_depth=s.rr_depth,
                                             weight=s.sample_weight, **by_pixel)
                return sums, built.compiled

            try:
                async with self.mitsuba:
                    tile, kernels = await self._on_mitsuba_thread(render)
            except Exception as error:  # noqa: BLE001 (Mitsuba raises RuntimeError and others)
                raise RenderFailure(FailureKind.RENDER_ERROR, f"{type(error).__name__}: "
                                    f"{error}") from None
            if tile.nonfinite:
                raise RenderFailure(FailureKind.NONFINITE_PIXELS, f"{tile.nonfinite} of "
                                    f"{tile.region.size} pixels are NaN or Inf; not shipped")
            data = await asyncio.to_thread(tile.to_npy)
            ref = await self._store(data)
        except RenderFailure as error:
            return self._failed(task, plan, error.kind, error.detail)
        except ValueError as error:  # rules refusing the task's inputs
            return self._failed(task, plan, FailureKind.INTERNAL_ERROR, str(error))
        if tile.uniform_for:
            plan = dataclasses.replace(plan, left_out=(
                f"sample map rendered as its mean, {tile.spp} spp for every pixel: the "
                f"{tile.uniform_for} cannot vary samples by pixel",) + tuple(plan.left_out))
        if tile.split_by_samples:
            left_out = (f"split by samples: the integrator splats to the whole film, so this task "
                        f"is {tile.split_by_samples} spp of the whole image (mi.render), not "
                        f"{plan.spec.spp} spp of its rectangle",) + tuple(plan.left_out)
            plan = dataclasses.replace(plan, left_out=left_out)
        t_real = max(tile.seconds, 1e-6)
        t_est = self._estimate(task, work, plan, grown.size)
        region = tile.region
        result = TileResult(work_id=task.work_id, task_id=task.task_id, spec=plan.spec,
                            tile=ref, region=region, t_real=t_real, t_est=t_est, rl=plan.rl,
                            ls=plan.ls, ibs=plan.ibs, nonfinite_pixels=0,
                            left_out=plan.left_out[:8],
                            kernels=kernels, pass_index=task.pass_index,
                            density=None if tile.split_by_samples else tile.density,
                            samples=tile.samples)
        if t_est is not None:
            before, self.vcp = self.vcp, update_vcp(self.vcp, t_est=t_est, t_real=t_real)
            self.log.info("work %s task %s: T_est %.4f s T_real %.4f s: V_cp %.4f -> %.4f",
                          task.work_id, task.task_id, t_est, t_real, before, self.vcp)
        return inform(result)

    def _estimate(self, task: RenderTask, work: TakenWork | None, plan: TilePlan,
                  tile_px: int) -> float | None:
        bid = work.bids.get(task.task_id) if work else None
        if bid is None and work is not None:
            cost = work.costs.get(task.task_id)
            bid = cost / self.vcp if cost else None
        if bid is None:
            return None
        seconds = expected_seconds(bid, baseline_spp=task.baseline.spp, spp=plan.spec.spp,
                                   rect_px=task.rect.size, tile_px=tile_px)
        return min(max(seconds, 1e-9), 1e7)

    async def _store(self, data: bytes) -> BlobRef:
        url = await self._repository()
        try:
            return await self._blobs.upload(url, data)
        except BlobError as error:
            self.directory.forget("repository")  # ask again next time: it may have moved
            raise RenderFailure(FailureKind.STORE_FAILED, error.detail) from None

    async def _repository(self) -> str:
        if self.directory is None:
            raise RenderFailure(FailureKind.STORE_FAILED, "not joined to the platform")
        try:
            access = await self.directory.repository()
        except ServiceUnavailable as error:
            raise RenderFailure(FailureKind.STORE_FAILED, str(error)) from None
        self._blobs.remember_credential(access.base_url, access.credential)
        return access.base_url
