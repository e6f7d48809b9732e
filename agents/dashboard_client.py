"""The dashboard's side of the farm: a client agent that speaks the Master's queue ontology.

    async with DashboardClient(endpoint, ams=..., token=...) as farm:
        await farm.watch(on_status)              # fipa-subscribe queue-query: every change
        work_id = await farm.submit_scene(SceneSubmission(scene="scene.xml", ...))
        await farm.act(work_id, "cancel")        # fipa-request control-work

It is a `RenderClient` (admitted by the AMS with the farm's join token, uploads scenes to the
Model Repository) and nothing more: every view and control goes to the Master as a
`magarro-farm` message (docs/ontology-farm.md), so the web server holds no state of the farm's
own, only the last `queue-status` the Master sent.
"""

from __future__ import annotations

import asyncio
import logging
import multiprocessing
import uuid
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Annotated

import msgspec
from msgspec import Meta

from magarro.agents.client import RenderClient
from magarro.ontology.farm import (
    Priority, QueueStatus, Requirement, SubmitWork, Tag, WorkQueued, parse_frames,
)
from magarro.ontology.rendering import (
    MAX_TASKS, Depth, Extent, Level, Samples, Text, Variant, WorkRequest,
)

log = logging.getLogger("magarro.dashboard")

ACTIONS = ("cancel", "pause", "resume", "retry")
REQUEST_TIMEOUT_S = 30.0
SUBSCRIPTION_S = 24 * 3600.0   # a subscription's reply-by; renewed when it ends
RESUBSCRIBE_S = 2.0            # wait before asking again after a subscription ended


class FarmError(Exception):
    """The Master refused or failed a request; the message says why, in the Master's words."""

    def __init__(self, message: str, *, status: int = 409) -> None:
        super().__init__(message)
        self.status = status   # the HTTP status the web server answers with


class SceneSubmission(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True,
                      rename="kebab"):
    """A work as the page's form or `POST /api/works` names it (kebab-case fields, as the rest
    of the API): a scene file on the machine that runs `magarro serve`, or a built-in name, and
    the options of `magarro submit` with their defaults. The ranges are the ontology's."""

    scene: Annotated[str, Meta(min_length=1, max_length=4096)]
    width: Extent | None = None
    height: Extent | None = None
    spp: Samples | None = None
    max_depth: Depth | None = None
    level: Annotated[int, Meta(ge=1, le=3)] = 3
    tasks: Annotated[int, Meta(ge=1, le=MAX_TASKS)] = 16
    opt: Level = Level.N
    variant: Variant | None = None
    priority: Priority = 0
    frames: str | None = None          # "1-48" or "1-48:2" (parse_frames)
    tags: Annotated[tuple[Tag, ...], Meta(max_length=32)] = ()
    name: Text = ""
    asset_dirs: Annotated[tuple[Text, ...], Meta(max_length=32)] = ()

    @staticmethod
    def from_json(data: object) -> SceneSubmission:
        """From the body of `POST /api/works` (numbers may be strings, as a form sends them);
        ValueError naming the bad field."""
        if not isinstance(data, dict):
            raise ValueError("the body must be a JSON object")
        data = {k: v for k, v in data.items() if v not in (None, "")}   # a form's empty field
        try:
            submission = msgspec.convert(data, SceneSubmission, strict=False)
        except msgspec.ValidationError as error:
            raise ValueError(str(error)) from None
        if not submission.scene.strip():
            raise ValueError("scene: the path of a Mitsuba XML file (or a built-in scene name)")
        if submission.frames is not None:
            parse_frames(submission.frames)
        return submission


class DashboardClient(RenderClient):
    """A `RenderClient` whose queue requests raise `FarmError` with the Master's reason, and
    whose subscription outlives the end of one fipa-subscribe."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._watcher: asyncio.Task | None = None
        self._handle = None
        self._packer: ProcessPoolExecutor | None = None   # checks and packs submitted scenes

    async def queue(self) -> QueueStatus:
        """The Master's answer to a queue-query (fipa-query)."""
        outcome = await self.queue_status(timeout=REQUEST_TIMEOUT_S)
        if not outcome.ok or not isinstance(outcome.content, QueueStatus):
            raise FarmError(f"the Master did not answer the queue query: {_why(outcome)}",
                            status=502)
        return outcome.content

    async def watch(self, on_status: Callable[[QueueStatus], None]) -> None:
        """Subscribes to the queue: `on_status` gets the Master's answer now and every
        queue-status it sends after; a subscription that ends is renewed."""
        on_status(await self.queue())
        self._watcher = asyncio.ensure_future(self._subscribed(on_status))

    async def _subscribed(self, on_status) -> None:
        def on_inform(status) -> None:
            if isinstance(status, QueueStatus):
                on_status(status)

        while True:
            self._handle = await self.watch_queue(on_inform, timeout=SUBSCRIPTION_S)
            outcome = await asyncio.shield(self._handle.ended)
            log.warning("queue subscription ended: %s; subscribing again", _why(outcome))
            await asyncio.sleep(RESUBSCRIBE_S)
            try:  # what changed while no subscription was open
                on_status(await self.queue())
            except FarmError as error:
                log.warning("%s", error)

    async def submit_scene(self, submission: SceneSubmission) -> str:
        """Checks and packs the scene (one package per frame), stores the packages in the
        Repository and sends submit-work; the id the Master queued the work under."""
        loop = asyncio.get_running_loop()
        if self._packer is None:
            self._packer = ProcessPoolExecutor(max_workers=1,
                                               mp_context=multiprocessing.get_context("spawn"))
        packages, problem = await loop.run_in_executor(self._packer, checked_packages,
                                                       submission)
        if problem:
            raise FarmError(f"scene {submission.scene}: {problem}", status=400)
        refs = [await self.store(package) for package in packages]
        s = submission
        request = WorkRequest(work_id=f"w-{uuid.uuid4().hex[:16]}", scene=refs[0],
                              scene_name=(s.name or s.scene)[:4096], level=s.level,
                              tasks=s.tasks, optimisation=s.opt, spp=s.spp,
                              max_depth=s.max_depth, variant=s.variant)
        frames = parse_frames(s.frames) if s.frames else None
        outcome = await self.submit(SubmitWork(
            request=request, priority=s.priority, frames=frames,
            requires=Requirement(tags=s.tags) if s.tags else None,
            frame_scenes=tuple(refs) if frames else ()), timeout=REQUEST_TIMEOUT_S)
        if not outcome.ok or not isinstance(outcome.content, WorkQueued):
            raise FarmError(f"the Master did not queue the work: {_why(outcome)}")
        return outcome.content.work_id

    async def act(self, work_id: str, action: str) -> None:
        """control-work; FarmError with the Master's reason when it refuses."""
        if action not in ACTIONS:
            raise FarmError(f"{action!r} is not one of {', '.join(ACTIONS)}", status=400)
        outcome = await self.control(work_id, action, timeout=REQUEST_TIMEOUT_S)
        if not outcome.ok:
            raise FarmError(f"{action} {work_id}: {_why(outcome)}")

    async def close(self) -> None:
        if self._watcher is not None:
            self._watcher.cancel()
            self._watcher = None
        if self._handle is not None and self._handle.active:
            try:
                await asyncio.wait_for(self._handle.cancel(2.0), 3.0)
            except Exception:  # noqa: BLE001 (closing: the Master drops it when we go)
                pass
        if self._packer is not None:
            self._packer.shutdown(wait=False, cancel_futures=True)
            self._packer = None
        await super().close()


def checked_packages(s: SceneSubmission) -> tuple[list[bytes], str]:
    """(one scene package per frame, "") or ([], Mitsuba's own message): the scene loaded and
    checked as `magarro submit` does (the first frame; every frame's file of a sequence).
    Runs in a worker process: Mitsuba loading a scene in one thread while the Analyst renders
    in another of the same process breaks that render (measured: `jit_var_gather(): attempted
    to gather from an empty array!`)."""
    from magarro.agents.work_settings import scene_baseline
    from magarro.agents.commands.submit import frame_sources
    from magarro.agents.scene_package import ScenePackageError, pack_scene
    from magarro.render.scene import SceneError, load_scene
    from magarro.render.variant import VariantError

    try:
        frames = parse_frames(s.frames).frames() if s.frames else None
        sources = frame_sources(s.scene, frames)
        first, params = sources[0]
        loaded = load_scene(first, width=s.width, height=s.height, variant=s.variant,
                            params=params)
        baseline, _ = scene_baseline(loaded, spp=s.spp, max_depth=s.max_depth)
        return [pack_scene(source, width=s.width, height=s.height, baseline=baseline,
                           asset_dirs=[Path(d) for d in s.asset_dirs], params=params)
                for source, params in sources], ""
    except (SceneError, ScenePackageError, VariantError, ValueError, OSError) as error:
        return [], str(error)


def _why(outcome) -> str:
    """The reason of an outcome in the Master's words (its magarro-error term, if any)."""
    content = outcome.content
    reason = getattr(content, "reason", None) if content is not None else None
    return f"{outcome.kind} {reason or outcome.reason or ''}".strip()[:2000]
