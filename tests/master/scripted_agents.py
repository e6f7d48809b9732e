"""Scripted render agents and a scripted Analyst: the Master's peers, played by the test.

The render side of the Master's protocol lives here, in one place, as main speaks it:

| conversation | the Master sends | a scripted agent answers |
|---|---|---|
| fipa-request | `prepare-scene` | inform, the same term; or (`Script.pilot`) agree, then inform `profile-report` with its stripes of the whole-image pilot |
| fipa-request | `work-announcement` | agree, then inform `profile-report` (a cost per task it was asked to profile, its pilot's sums); or refuse; or silence |
| fipa-contract-net | cfp `call-for-bids` | propose `bid` (the open tasks, most complex first), refuse, a malformed propose, or a propose after the reply-by |
| | accept-proposal `render-task` | `bb-write-real` to the Blackboard, then inform `tile-result` (sums in the Repository); or failure `task-failed`; or a tile whose sums have the wrong shape |
| | reject-proposal (the bid) | nothing |
| Master -> Analyst, fipa-request | `analyse-scene` | inform `analysis` (the test's tasks) |

Every sum a scripted agent ships is one flat colour per agent (R, G, B and weight of all
samples, then of the odd half: the `.npy` layout of `magarro.render.sample_sums`), so the
composed image says, pixel by pixel, which agent's samples made it: whatever the weights of the
pilot and the task, a task's pixels are its agent's colour.
"""

from __future__ import annotations

import asyncio
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone

import msgspec
import numpy as np

from magarro.agents.blob_store import BlobClient
from magarro.ontology.baseline import Baseline
from magarro.ontology.errors import ERROR_ONTOLOGY, error_content
from magarro.ontology.rendering import (
    ONTOLOGY_NAME as RENDERING, AnalyseScene, Analysis, Bid, BidChoice, CallForBids,
    ChooseRoulette, FailureKind, PrepareScene, ProfileReport, Rectangle, RenderTask, TaskCost,
    TaskFailed,
    TaskOutline, TileResult, TileSpec, WorkAnnouncement,
)
from magarro.ontology.agent_management import ServiceDescription
from magarro.platform.agent import FipaAgent
from magarro.platform.interaction import Incoming, Reply, agree, failure, inform, propose, refuse
from magarro.platform.membership import join
from magarro.render.sample_sums import array_to_npy

VARIANT = "llvm_ad_rgb"

# What a scripted agent does with an accept-proposal, one per task it is awarded, in order
# (the last is repeated).
TILE = "tile"              # renders: its colour, the task's region, t_real `seconds`
FAIL = "fail"              # failure task-failed (render-error)
BAD_TILE = "bad-tile"      # inform tile-result whose sums have the wrong shape

# What it does with a work-announcement (besides "profile").
SILENT = "silent"          # never answers (not even agree)

# What it does with a cfp.
BID = "bid"                # propose every open task, most complex first
REFUSE = "refuse"          # refuse (busy)
MALFORMED = "malformed"    # propose a content that is no bid (missing its choices)
LATE = "late"              # propose, but after the cfp's reply-by


def sums(colour: Sequence[float], height: int, width: int, weight: float = 1.0) -> np.ndarray:
    """Flat sums of one colour: (h, w, 8), all samples then the odd half."""
    data = np.zeros((height, width, 8), dtype=np.float32)
    data[..., 0:3] = np.asarray(colour, dtype=np.float32) * weight
    data[..., 3] = weight
    data[..., 4:7] = np.asarray(colour, dtype=np.float32) * weight / 2
    data[..., 7] = weight / 2
    return data


def outlines(width: int, height: int, complexities: Sequence[float]) -> tuple[TaskOutline, ...]:
    """Vertical strips covering the image, task `t<i>` with complexity `complexities[i]`."""
    step = width // len(complexities)
    return tuple(TaskOutline(task_id=f"t{i}", rect=Rectangle(
        x=i * step, y=0, width=step if i < len(complexities) - 1 else width - i * step,
        height=height), complexity=c, cost=0.01) for i, c in enumerate(complexities))


class ScriptedAnalyst(FipaAgent):
    """Answers every `analyse-scene` with `tasks` on a `width` x `height` image."""

    def __init__(self, jid: str, password: str, *, width: int, height: int,
                 tasks: tuple[TaskOutline, ...], baseline_spp: int = 16, **kwargs) -> None:
        super().__init__(jid, password, **kwargs)
        self.width, self.height, self.tasks, self.baseline_spp = width, height, tasks, baseline_spp
        self.requests: list[AnalyseScene] = []
        self.roulette = None     # a `roulette` term to answer a probe-roulette request with
        self.probed = False      # a choose-roulette with `probe` answered: the choice is made

    async def setup(self) -> None:
        self.serve_requests(RENDERING, self._on_request)

    async def _on_request(self, incoming: Incoming) -> Reply:
        if isinstance(incoming.content, ChooseRoulette) and self.roulette is not None:
            # as the real Analyst: without `probe` only a choice made before (by a probe)
            self.requests.append(incoming.content)
            if incoming.content.probe:
                self.probed = True
            if not self.probed:
                return failure(error_content("no roulette choice made yet"),
                               ontology=ERROR_ONTOLOGY)
            return inform(self.roulette)
        if not isinstance(incoming.content, AnalyseScene):
            return refuse(error_content("not an analyse-scene"), ontology=ERROR_ONTOLOGY)
        self.requests.append(incoming.content)
        return inform(Analysis(work_id=incoming.content.work_id, image_width=self.width,
                               image_height=self.height,
                               baseline=Baseline(spp=self.baseline_spp, max_depth=8),
                               tasks=self.tasks, seconds=0.01,
                               roulette=self.roulette
                               if self.probed and incoming.content.probe_roulette else None))


@dataclass
class Script:
    """What one scripted render agent does; `log` records what it was sent, in order."""

    colour: tuple[float, float, float]
    announce: str = "profile"                 # or REFUSE, SILENT
    cfp: Sequence[str] = (BID,)               # per cfp, in order (the last repeats)
    accept: Sequence[str] = (TILE,)           # per accept-proposal, in order (the last repeats)
    seconds: float = 0.05                     # the t_real it reports (and its bids' t_est)
    delay: float = 0.0                        # wall seconds it takes over each accepted task
    # (width, height): prepare-scene renders its stripes of the whole-image pilot, taking
    # `prepare_delay` wall seconds; None: it answers the prepare-scene at once, no pilot
    pilot: tuple[int, int] | None = None
    prepare_delay: float = 0.0
    continuation: str = "render"              # pilot-pass 1: render it, or REFUSE
    log: list[tuple[str, str]] = field(default_factory=list)   # (performative, task or work)
    profiles: list[tuple[str, ...]] = field(default_factory=list)  # each announcement's profile
    prepares: list[tuple[int, int]] = field(default_factory=list)  # (pilot-index, pilot-pass)

    def next(self, what: str) -> str:
        steps = self.cfp if what == "cfp" else self.accept
        done = sum(1 for p, _ in self.log if p == what)
        return steps[min(done, len(steps) - 1)]


class ScriptedRenderAgent(FipaAgent):
    """A render agent that joins the platform (AMS, the `render` service at the DF) and answers
    the Master by its `Script`, with sums uploaded to the Repository at `repository_url`."""

    def __init__(self, jid: str, password: str, *, ams: str, script: Script,
                 blobs: BlobClient, repository_url: str, blackboard: str, **kwargs) -> None:
        super().__init__(jid, password, **kwargs)
        self.ams, self.script, self.blobs = ams, script, blobs
        self.repository_url, self.blackboard = repository_url, blackboard
        self.membership = None
        self.announcements: dict[str, WorkAnnouncement] = {}
        self.rr_depths: list[tuple[str, str, int | None]] = []   # (what, work, rr_depth)

    async def setup(self) -> None:
        self.serve_requests(RENDERING, self._on_request)
        self.serve_contract_net(RENDERING, self._on_cfp, self._on_accept, self._on_reject)

    async def join_platform(self) -> None:
        self.membership = await join(self, self.ams, lease=30.0, services=(ServiceDescription(
            type="render", protocols=("fipa-contract-net", "fipa-request"),
            ontologies=(RENDERING,)),))

    async def leave_platform(self) -> None:
        if self.membership is not None:
            membership, self.membership = self.membership, None
            await asyncio.wait_for(membership.leave(), 5.0)

    # -- fipa-request ------------------------------------------------------------------------

    async def _on_request(self, incoming: Incoming) -> Reply:
        match incoming.content:
            case PrepareScene() as prepare:
                self.script.log.append(("prepare-scene", prepare.work_id))
                self.rr_depths.append(("prepare-scene", prepare.work_id, prepare.rr_depth))
                self.script.prepares.append((prepare.pilot_index, prepare.pilot_pass))
                if self.script.pilot is None or not prepare.pilot_parts:
                    return inform(prepare)
                if prepare.pilot_pass and self.script.continuation == REFUSE:
                    return refuse(error_content("scripted: no continuation"),
                                  ontology=ERROR_ONTOLOGY)
                return agree(then=lambda: self._stripes(prepare))
            case WorkAnnouncement() as announcement:
                self.script.log.append(("work-announcement", announcement.work_id))
                self.script.profiles.append(announcement.profile)
                if self.script.announce == REFUSE:
                    return refuse(error_content("scripted: not taking works"),
                                  ontology=ERROR_ONTOLOGY)
                if self.script.announce == SILENT:
                    await asyncio.Event().wait()     # until the agent stops
                self.announcements[announcement.work_id] = announcement
                return agree(then=lambda: self._profile(announcement))
            case _:
                return refuse(error_content("scripted: unexpected request"),
                              ontology=ERROR_ONTOLOGY)

    async def _stripes(self, prepare: PrepareScene) -> Reply:
        """Its stripes of the whole-image pilot (agents/pilot_plan), its colour, over the image."""
        from magarro.agents.pilot_plan import pilot_stripes

        await asyncio.sleep(self.script.prepare_delay)
        width, height = self.script.pilot
        spp = prepare.pilot_spp or 2
        data = np.zeros((height, width, 8), dtype=np.float32)
        for r in pilot_stripes(prepare.pilot_index, prepare.pilot_parts, width, height):
            data[r.y:r.y + r.height, r.x:r.x + r.width] = sums(self.script.colour, r.height,
                                                               r.width, weight=spp)
        pilot = await self.blobs.upload(self.repository_url, array_to_npy(data))
        self.script.log.append(("prepare-answered", prepare.work_id))
        return inform(ProfileReport(work_id=prepare.work_id, vcp=1.0, pilot=pilot, pilot_spp=spp,
                                    pilot_region=Rectangle(x=0, y=0, width=width, height=height),
                                    pilot_seconds=0.01))

    async def _profile(self, announcement: WorkAnnouncement) -> Reply:
        """A cost per profiled task, and the pilot's sums over the profiled tasks' bounds."""
        chosen = [t for t in announcement.tasks if t.task_id in announcement.profile]
        spp = announcement.pilot_spp or 1
        report = ProfileReport(work_id=announcement.work_id, vcp=1.0, costs=tuple(
            TaskCost(task_id=t.task_id, cost=self.script.seconds, profile_seconds=0.001,
                     profile_spp=spp) for t in chosen))
        if not chosen:
            return inform(report)
        x0 = min(t.rect.x for t in chosen)
        x1 = max(t.rect.x + t.rect.width for t in chosen)
        region = Rectangle(x=x0, y=0, width=x1 - x0, height=announcement.image_height)
        pilot = await self.blobs.upload(self.repository_url, array_to_npy(
            sums(self.script.colour, region.height, region.width, weight=spp)))
        return inform(msgspec.structs.replace(report, pilot=pilot, pilot_region=region,
                                              pilot_spp=spp))

    # -- fipa-contract-net -------------------------------------------------------------------

    async def _on_cfp(self, incoming: Incoming) -> Reply:
        cfp = incoming.content
        step = self.script.next("cfp")
        self.script.log.append(("cfp", cfp.work_id if isinstance(cfp, CallForBids) else "?"))
        if step == REFUSE or not isinstance(cfp, CallForBids) or not cfp.tasks:
            return refuse(error_content("scripted: busy"), ontology=ERROR_ONTOLOGY)
        if step == MALFORMED:
            return propose(f'{{"@type": "bid", "work-id": "{cfp.work_id}"}}')
        ranked = sorted(cfp.tasks, key=lambda t: (-t.complexity, t.task_id))
        bid = Bid(work_id=cfp.work_id, choices=tuple(
            BidChoice(task_id=t.task_id, t_est=self.script.seconds) for t in ranked))
        if step == LATE:
            reply_by = incoming.message.reply_by
            left = (reply_by - datetime.now(timezone.utc)).total_seconds() if reply_by else 1.0
            await asyncio.sleep(max(0.0, left) + 0.5)
        return propose(bid)

    async def _on_reject(self, incoming: Incoming) -> None:
        self.script.log.append(("reject-proposal", ""))

    async def _on_accept(self, incoming: Incoming) -> Reply:
        task = incoming.content
        step = self.script.next("accept-proposal")
        self.script.log.append(("accept-proposal", getattr(task, "task_id", "?")))
        if not isinstance(task, RenderTask):
            return failure(error_content("scripted: accept-proposal without a render-task"),
                           ontology=ERROR_ONTOLOGY)
        self.rr_depths.append(("render-task", task.work_id, task.baseline.rr_depth))
        spec = TileSpec(scene_sha256=task.scene.sha256, image_width=task.image_width,
                        image_height=task.image_height, rect=task.rect,
                        spp=task.spp or task.baseline.spp, max_depth=task.baseline.max_depth,
                        seed=task.seed, variant=VARIANT, sample_weight=task.sample_weight)
        if step == FAIL:
            return failure(TaskFailed(work_id=task.work_id, task_id=task.task_id, spec=spec,
                                      kind=FailureKind.RENDER_ERROR, detail="scripted failure"))
        await asyncio.sleep(self.script.delay)
        r = task.rect
        height, width = (r.height, r.width) if step == TILE else (r.height + 1, r.width)
        data = sums(self.script.colour, height, width, weight=spec.spp * task.sample_weight)
        tile = await self.blobs.upload(self.repository_url, array_to_npy(data))
        result = TileResult(work_id=task.work_id, task_id=task.task_id, spec=spec, tile=tile,
                            t_real=self.script.seconds, t_est=self.script.seconds)
        # T_real goes in the tile result only, as the real agent's: the Master journals it to
        # the Blackboard once it accepted the tile (agents/work_progress.py)
        return inform(result)
