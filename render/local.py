"""The local path: importance map, partition, tiles and composition in one process, no agents.

It is the baseline the agents must beat and the fallback when no XMPP is wanted. Every task is
rendered with the scene's baseline settings (its own seed); what the partition says could be
left out is reported, not applied.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from magarro.render.importance import ImportanceMap, importance_map
from magarro.render.interpolation_band import Composition, compose
from magarro.render.metrics import ErrorReport, error_report
from magarro.render.partition import Partition, partition
from magarro.render.scene import LoadedScene
from magarro.render.tile import RenderedTile, render_tile, task_seed


@dataclass(frozen=True, kw_only=True)
class LocalOptions:
    level: int = 3
    tasks: int = 16
    min_size: int = 8
    spp: int | None = None          # default: the scene's baseline
    max_depth: int | None = None    # default: the scene's baseline
    band: int = 2
    seed: int = 0
    map_spp: int | None = None
    map_block: int | None = None    # "timed" maps only
    map_method: str = "auto"


@dataclass(frozen=True, kw_only=True, eq=False)
class LocalResult:
    importance: ImportanceMap
    partition: Partition
    tiles: tuple[RenderedTile, ...]
    composition: Composition
    phases: dict[str, float]
    error: ErrorReport | None

    @property
    def image(self) -> np.ndarray:
        return self.composition.image


def render_local(scene: LoadedScene, options: LocalOptions = LocalOptions(), *,
                 reference: np.ndarray | None = None) -> LocalResult:
    phases: dict[str, float] = {}
    t0 = time.perf_counter()
    imap = importance_map(scene, method=options.map_method, spp=options.map_spp, block=options.map_block,
                          seed=options.seed)
    phases["importance_map"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    parts = partition(imap, level=options.level, tasks=options.tasks, min_size=options.min_size)
    phases["partition"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    baseline = scene.baseline.overridden(spp=options.spp or None, max_depth=options.max_depth or None)
    tiles = tuple(
        render_tile(scene, task.rect, spp=baseline.spp, max_depth=baseline.max_depth,
                    band=options.band, seed=task_seed(options.seed, int(task.task_id)),
                    rr_depth=baseline.rr_depth, task_id=task.task_id)
        for task in parts.tasks)
    phases["tiles"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    composition = compose([(t, t.pixels) for t in tiles], scene.width, scene.height)
    phases["composition"] = time.perf_counter() - t0
    error = None
    if reference is not None:
        t0 = time.perf_counter()
        error = error_report(reference, composition.image)
        phases["error"] = time.perf_counter() - t0
    return LocalResult(importance=imap, partition=parts, tiles=tiles, composition=composition,
                       phases=phases, error=error)


def report(result: LocalResult, loaded: LoadedScene, **extra) -> dict:
    """A JSON-friendly report: phases, per-task settings and times, what was left out, error."""
    return {
        "scene": loaded.name, "digest": loaded.digest, "variant": loaded.variant,
        "width": loaded.width, "height": loaded.height,
        "baseline": {"spp": loaded.baseline.spp, "max_depth": loaded.baseline.max_depth},
        "level": result.partition.level, "tasks": len(result.partition.tasks),
        "imbalance_predicted": result.partition.imbalance,
        "phases_seconds": result.phases,
        "total_seconds": sum(result.phases.values()),
        "left_out": list(result.partition.left_out),
        "rejected_tiles": [{"task_id": r.task_id, "reason": r.reason} for r in result.composition.rejected],
        "uncovered_pixels": result.composition.uncovered_pixels,
        "error": result.error.as_dict() if result.error else None,
        "per_task": [dict(tile.record(), predicted_seconds=result.importance.predicted_seconds(
            tile.spec.tile, spp=tile.spec.spp)) for tile in result.tiles],
        **extra,
    }
