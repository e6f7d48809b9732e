"""The Analyst agent: where is the image expensive, and how to split it (workflow step 2).

Role: fipa-request responder for `analyse-scene` (magarro-rendering). It fetches the scene
package from the Model Repository (digest checked), renders the importance map (a timed pass at
a few percent of the samples, `magarro.render.importance`) and partitions the image at the
level asked (`magarro.render.partition`), answering an `analysis`: one `task-outline` per task
with what the fuzzy rules read (complexity, neighbour difference, size), what the task does
not need (background only, no specular surface, uniform cost) and its cost per block of
pixels (`cost-map`, `magarro.render.block_cost`: what the Master's sample map weighs).
Also a responder for `choose-roulette` (the default rules, asked before the render agents warm
their kernels): where Russian roulette starts at the work's max_depth (`roulette`:
render/roulette probes the candidates, rules/roulette chooses), or, without `probe`, only a
choice made before; an `analyse-scene` with `probe-roulette` carries the choice in its
analysis (never probing: the analysis is on the work's critical path).

State owned: loaded scenes by package digest (the last few), unpacked in the cache folder, and
the map of each (`maps`): the map is a deterministic pass over the scene alone, so a later work
of the same package (another budget, spp or partition) partitions the map it has; likewise the
roulette choice of each package, variant and max_depth (`roulettes`). Every render
runs in a worker thread: the agent keeps answering while it analyses.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections import OrderedDict

import msgspec

from magarro.agents.blob_store import BlobClient
from magarro.agents.scene_cache import SceneCache, SceneUnavailable
from magarro.ontology.rendering import (
    ONTOLOGY_NAME, RENDERING, AnalyseScene, Analysis, ChooseRoulette, Roulette, RouletteCandidate,
)
from magarro.platform.agent import FipaAgent
from magarro.platform.interaction import Incoming, Reply, agree, failed_because, inform, refused_because
from magarro.rules.roulette import probes_by_samples

log = logging.getLogger(__name__)

SCENES_KEPT = 2
# The analysis with its cost maps stays within 3/4 of an ACL content (platform/acl: 64 KiB):
# 640x480 in 16 tasks, maps of 8x8 blocks, is about 20 KB.
COST_MAPS_BYTES = 48 * 1024


class AnalystAgent(FipaAgent):
    """`AnalystAgent(jid, password, blobs=BlobClient, variant=None)`."""

    def __init__(self, jid: str, password: str, *, blobs: BlobClient, variant: str | None = None,
                 **kwargs) -> None:
        super().__init__(jid, password, **kwargs)
        self.mitsuba = asyncio.Lock()
        # Unpacked into the cache's folder of its digest, shared with this machine's agents.
        self.scenes = SceneCache(blobs, mitsuba=self.mitsuba, keep=SCENES_KEPT, variant=variant)
        # (package digest, variant) -> its map. A work's analysis is on the critical path: its
        # agents wait for it once their pilot bands are done, and on 2 cores the map shares
        # them with those bands (1.3-1.8 s for a 0.3 CPU-s map at 640x480, run C and later).
        self.maps: OrderedDict[tuple[str, str], object] = OrderedDict()
        # (package digest, variant, max_depth) -> its Roulette (the probe: 0.8-1.0 CPU s at
        # 640x480, bench/roulette.py --probe)
        self.roulettes: OrderedDict[tuple[str, str, int], Roulette] = OrderedDict()
        # (digest, variant, the request's max_depth or None) -> the key above (its depth known)
        self.known: dict[tuple[str, str, int | None], tuple[str, str, int]] = {}

    async def setup(self) -> None:
        self.serve_requests(ONTOLOGY_NAME, self._on_request)

    async def _on_request(self, incoming: Incoming) -> Reply:
        match incoming.content:
            case AnalyseScene() as job:
                return agree(then=lambda: self._analyse(job))
            case ChooseRoulette() as job:
                return agree(then=lambda: self._choose_roulette(job))
            case other:
                return refused_because(f"{type(other).__name__} is not an analyse-scene request")

    async def _analyse(self, job: AnalyseScene) -> Reply:
        started = time.perf_counter()
        try:
            scene = await self.scenes.scene(job.scene, variant=job.variant)
        except SceneUnavailable as error:
            return failed_because(f"scene {job.scene.sha256[:12]} unavailable: {error}")
        key = (job.scene.sha256, job.variant or "")
        depth = scene.baseline.max_depth if job.max_depth is None else job.max_depth
        roulette_key = (*key, depth)
        try:
            async with self.mitsuba:   # one Mitsuba call at a time (see RenderAgent.mitsuba)
                imap, parts = await asyncio.to_thread(self._partition, scene, job,
                                                      self.maps.get(key))
        except Exception as error:  # noqa: BLE001 (a Mitsuba error becomes a FIPA failure)
            return failed_because(f"analysis of {scene.name} failed: {error}")
        roulette = None
        if job.probe_roulette:
            self.known[(*key, job.max_depth)] = roulette_key
            # the choice made for this work's choose-roulette, if any (never probed here: the
            # analysis is on the work's critical path)
            roulette = self.roulettes.get(roulette_key)
            if roulette is not None:
                roulette = msgspec.structs.replace(roulette, seconds=0.0)
        _keep(self.maps, key, imap)
        from magarro.render.block_cost import with_cost_maps

        def analysis(tasks):
            return Analysis(work_id=job.work_id, image_width=scene.width,
                            image_height=scene.height, baseline=scene.baseline, tasks=tasks,
                            left_out=tuple(parts.left_out)[:64],
                            seconds=time.perf_counter() - started, roulette=roulette)

        # Each task's map per block of its sample map (where the Master's map finds samples
        # dear), coarser until the analysis fits its message with room to spare.
        tasks = with_cost_maps(parts.tasks, imap.cost, lambda tasks: len(
            RENDERING.encode(analysis(tasks)).encode()) <= COST_MAPS_BYTES)
        return inform(analysis(tasks))

    async def _choose_roulette(self, job: ChooseRoulette) -> Reply:
        known = self.roulettes.get(self.known.get((job.scene.sha256, job.variant or "",
                                                   job.max_depth), ()))
        def made_before() -> Reply:
            return inform(msgspec.structs.replace(known, seconds=0.0)) if known else \
                failed_because("no roulette choice made yet for this scene and depth")

        if not job.probe:
            return made_before()
        try:
            scene = await self.scenes.scene(job.scene, variant=job.variant)
        except SceneUnavailable as error:
            return failed_because(f"scene {job.scene.sha256[:12]} unavailable: {error}")
        if not probes_by_samples(scene.width, scene.height, job.spp or scene.baseline.spp,
                                 job.min_samples):
            return made_before()
        depth = scene.baseline.max_depth if job.max_depth is None else job.max_depth
        key = (job.scene.sha256, job.variant or "", depth)
        self.known[job.scene.sha256, job.variant or "", job.max_depth] = key
        try:
            return inform(await self._roulette(scene, key))
        except Exception as error:  # noqa: BLE001 (a Mitsuba error becomes a FIPA failure)
            return failed_because(f"roulette probe of {scene.name} failed: {error}")

    async def _roulette(self, scene, key: tuple[str, str, int]) -> Roulette:
        """The package's choice at depth key[2]: the cached one (seconds 0), else probed."""
        cached = self.roulettes.get(key)
        if cached is not None:
            self.roulettes.move_to_end(key)
            return msgspec.structs.replace(cached, seconds=0.0)
        async with self.mitsuba:   # one Mitsuba call at a time (see RenderAgent.mitsuba)
            roulette = await asyncio.to_thread(roulette_choice, scene, key[2])
        _keep(self.roulettes, key, roulette)
        return roulette

    @staticmethod
    def _partition(scene, job: AnalyseScene, imap=None):
        """The scene's map (`imap` when this package's is known) and the work's partition."""
        from magarro.render.importance import analysis_map
        from magarro.render.partition import partition

        imap = imap if imap is not None else analysis_map(scene)
        return imap, partition(imap, level=job.level, tasks=job.tasks, min_size=job.min_size)


def _keep(cache: OrderedDict, key, value) -> None:
    """`value` under `key`, the most recent; the oldest dropped beyond SCENES_KEPT."""
    cache[key] = value
    cache.move_to_end(key)
    while len(cache) > SCENES_KEPT:
        cache.popitem(last=False)


def roulette_choice(scene, max_depth: int) -> Roulette:
    """Where roulette starts in a work of `scene` at `max_depth`: the probe's candidates
    (render/roulette) and the choice among them (rules/roulette); the scene's own, with no
    candidates, when there is nothing to probe."""
    from magarro.render.roulette import probe
    from magarro.rules.roulette import RouletteFigures, candidates, choose

    started = time.perf_counter()
    own = scene.baseline.rr_depth
    figures = [RouletteFigures(rr_depth=f.rr_depth, variance=f.variance, cost=f.cost)
               for f in probe(scene, candidates(own, max_depth), max_depth=max_depth)]
    if not figures:
        return Roulette(rr_depth=own, own=own, max_depth=max_depth,
                        why="the scene's own: no other candidate at this depth")
    choice = choose(figures, own=own)
    return Roulette(rr_depth=choice.rr_depth, own=own, max_depth=max_depth, ratio=choice.ratio,
                    candidates=tuple(RouletteCandidate(rr_depth=f.rr_depth, variance=f.variance,
                                                       cost=f.cost) for f in figures),
                    why=choice.why, seconds=time.perf_counter() - started)
