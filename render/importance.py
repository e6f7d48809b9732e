"""The importance map: a grey-scale image whose value predicts what each pixel costs to render.

Two ways to make it. "paths" (vectorised variants, the default): a few cheap paths per pixel,
traced like the path tracer's, whose ray queries are counted, hits on a dense mesh weighted more
(`path_cost`); deterministic for a seed, so the same scene gives the same partition, and one timed
low-sample render turns the counts into seconds. "timed" (the scalar variant's): every block is
rendered as a film crop at about 1% of the samples and timed; whatever makes a pixel expensive
shows in its time, but on a loaded machine the timings of small blocks are noise (measured here
under a load of 4 on 2 cores: two timed maps of one scene had rank correlation 0.06).
One camera ray per pixel of a coarse grid also marks background and specular pixels, so a
partition can say where depth or samples are not needed.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from magarro.ontology.rectangle import Rectangle
from magarro.render.scene import LoadedScene

COMPILE_SUSPECT_SECONDS = 0.05
MAX_LANES = 1 << 20


@dataclass(frozen=True, eq=False)
class ImportanceMap:
    """Predicted render cost per pixel, full resolution.

    `cost[y, x]`: predicted seconds for that pixel at `baseline_spp` samples (excluding the fixed
    cost per render call, `call_seconds`). `background`/`delta`: per-pixel masks (camera ray
    misses / hits a mirror or glass). `seconds`: what making the map took.
    """

    cost: np.ndarray
    background: np.ndarray
    delta: np.ndarray
    block: int
    spp: int
    baseline_spp: int
    call_seconds: float
    seconds: float

    @property
    def width(self) -> int:
        return int(self.cost.shape[1])

    @property
    def height(self) -> int:
        return int(self.cost.shape[0])

    def predicted_seconds(self, rect: Rectangle, *, spp: int | None = None) -> float:
        """Predicted time of rendering `rect` at `spp` samples (default: the baseline)."""
        work = float(self.cost[rect.slices].sum())
        return self.call_seconds + work * (spp or self.baseline_spp) / self.baseline_spp

    def grey(self) -> np.ndarray:
        """The map as an 8-bit grey image: dark is cheap, white expensive (log scale)."""
        positive = self.cost[self.cost > 0]
        if positive.size == 0:
            return np.zeros(self.cost.shape, dtype=np.uint8)
        low, high = float(positive.min()), float(positive.max())
        if high <= low * (1 + 1e-9):
            return np.full(self.cost.shape, 128, dtype=np.uint8)
        scaled = (np.log(np.maximum(self.cost, low)) - math.log(low)) / (math.log(high) - math.log(low))
        return np.round(255 * np.clip(scaled, 0, 1)).astype(np.uint8)


ANALYSIS_LANES = 1 << 16


def analysis_map(scene: LoadedScene) -> ImportanceMap:
    """The Analyst's map: a fixed-size pass (ANALYSIS_LANES paths whatever the image, depth
    capped in path_cost), not calibrated by timed renders (each compiled a kernel for the whole
    film, about a second cold): the agents' pilots measure the costs, the partition needs only
    the ranks. At 1/16 of the default lanes the path-count map still ranks tile cost 0.93-0.99
    (Spearman) in 0.2-0.3 CPU s; the full pass took 15 s at 640x480."""
    method = "timed" if scene.variant.startswith("scalar") else "paths"
    return importance_map(scene, method=method, calibrate=False, max_lanes=ANALYSIS_LANES)


def importance_map(scene: LoadedScene, *, method: str = "auto", spp: int | None = None,
                   max_depth: int | None = None, seed: int = 0, block: int | None = None,
                   max_lanes: int = MAX_LANES, mask_pixels: int = 4096,
                   calibrate: bool = True) -> ImportanceMap:
    """The cost prediction of `scene`: `method` "paths" (deterministic path statistics, the
    default in vectorised variants) or "timed" (timed block renders, the scalar variant's).

    "paths" traces `spp` (default 4) cheap paths per pixel (at a lower resolution when
    width x height x spp exceeds `max_lanes`) and scales their cost to seconds with one timed
    full-image render at 1 spp (run twice: the first may compile its kernel).
    """
    if method == "auto":
        method = "timed" if scene.variant.startswith("scalar") else "paths"
    if method == "paths":
        return _paths_map(scene, spp=spp or 4, max_depth=max_depth, seed=seed, max_lanes=max_lanes,
                          mask_pixels=mask_pixels, calibrate=calibrate)
    if method != "timed":
        raise ValueError(f"importance map method must be 'auto', 'paths' or 'timed', got {method!r}")
    return timed_map(scene, block=block, spp=spp, max_depth=max_depth, seed=seed, mask_pixels=mask_pixels)


# Seconds of one unit of path cost (one ray query of one sample) when the map is not calibrated
# by timed renders: about 1.8 Msamples per CPU-second of a few queries each (llvm,
# docs/measured-facts.md#mitsuba-391-and-drjit-150).
# The agents' pilots measure the real costs; the partition needs only the map's ranks.
NOMINAL_UNIT_SECONDS = 1.0 / 6e6


def _paths_map(scene: LoadedScene, *, spp: int, max_depth: int | None, seed: int, max_lanes: int,
               mask_pixels: int, calibrate: bool = True) -> ImportanceMap:
    if spp < 1:
        raise ValueError(f"importance map spp must be >= 1, got {spp}")
    depth = max_depth or scene.baseline.max_depth
    started = time.perf_counter()
    scale = min(1.0, math.sqrt(max_lanes / (spp * scene.width * scene.height)))
    w, h = max(1, round(scene.width * scale)), max(1, round(scene.height * scale))
    low = scene.path_counts(w, h, spp=spp, max_depth=depth, seed=seed).cost()
    units = _upsample(low, scene.width, scene.height)
    # Seconds per unit of path cost: one full-image render at 1 spp, timed (twice: the first may
    # compile its kernel), less the fixed cost of a call, over the summed cost of one sample.
    if calibrate:
        call = _call_seconds(scene, 1, depth, seed)
        whole = Rectangle(0, 0, scene.width, scene.height)
        _timed(scene, whole, 1, depth, seed)
        spent = _timed(scene, whole, 1, depth, seed + 1)
        per_unit = max(spent - call, 0.02 * spent) * scene.baseline.spp / max(float(units.sum()), 1e-12)
    else:   # the pilot calibrates (agents): no render here, so nothing compiled for it
        call, per_unit = 0.0, NOMINAL_UNIT_SECONDS * scene.baseline.spp
    background, delta = _masks(scene, mask_pixels)
    return ImportanceMap(cost=units * per_unit, background=background, delta=delta, block=1, spp=spp,
                         baseline_spp=scene.baseline.spp, call_seconds=call,
                         seconds=time.perf_counter() - started)


def _upsample(low: np.ndarray, width: int, height: int) -> np.ndarray:
    h, w = low.shape
    rows = np.minimum((np.arange(height) + 0.5) * h / height, h - 1).astype(int)
    cols = np.minimum((np.arange(width) + 0.5) * w / width, w - 1).astype(int)
    return low[np.ix_(rows, cols)]


def timed_map(scene: LoadedScene, *, block: int | None = None, spp: int | None = None,
              max_depth: int | None = None, seed: int = 0, mask_pixels: int = 4096) -> ImportanceMap:
    """Time a few-sample render of every block of `scene` and return the cost prediction.

    `block` is the block side in pixels (default: about 12 blocks along the longer side, at
    least 8 pixels); `spp` defaults to about 1% of the baseline's (at least 4); `max_depth` to
    the baseline's depth. A block's first render compiles its crop's kernel (170-280 ms, cached
    on disk afterwards), so a cold cache makes the first map slow; such blocks are timed twice.
    """
    spp = spp or max(4, round(scene.baseline.spp / 100))   # about 1% of the baseline's samples
    if spp < 1:
        raise ValueError(f"importance map spp must be >= 1, got {spp}")
    width, height = scene.width, scene.height
    side = block or max(8, math.ceil(max(width, height) / 12))
    if side < 1:
        raise ValueError(f"importance map block must be >= 1 pixel, got {side}")
    depth = max_depth or scene.baseline.max_depth
    started = time.perf_counter()
    call = _call_seconds(scene, spp, depth, seed)
    cost = np.zeros((height, width), dtype=np.float64)
    per_pixel: list[float] = []                       # timed seconds per pixel so far
    for y in range(0, height, side):
        for x in range(0, width, side):
            rect = Rectangle(x, y, min(side, width - x), min(side, height - y))
            spent = _timed(scene, rect, spp, depth, seed)
            # A new crop compiles its kernel (100-300 ms) unless the disk cache has it: a time
            # far above the blocks' so far is compilation, so the block is timed again.
            if not per_pixel or spent > max(COMPILE_SUSPECT_SECONDS, 4 * rect.size * float(np.median(per_pixel))):
                spent = _timed(scene, rect, spp, depth, seed + 1)
            per_pixel.append(spent / rect.size)
            work = max(spent - call, 0.02 * spent) * scene.baseline.spp / spp
            cost[rect.slices] = work / rect.size
    background, delta = _masks(scene, mask_pixels)
    return ImportanceMap(cost=cost, background=background, delta=delta, block=side, spp=spp,
                         baseline_spp=scene.baseline.spp, call_seconds=call,
                         seconds=time.perf_counter() - started)


def _timed(scene: LoadedScene, rect: Rectangle, spp: int, depth: int, seed: int) -> float:
    t0 = time.perf_counter()
    scene.render(rect, spp=spp, max_depth=depth, seed=seed)
    return time.perf_counter() - t0


def uniform_map(width: int, height: int, *, value: float = 1e-6, baseline_spp: int = 16) -> ImportanceMap:
    """A map with the same cost everywhere (for tests and for the stiff case)."""
    return map_from_cost(np.full((height, width), value), baseline_spp=baseline_spp)


def map_from_cost(cost: np.ndarray, *, background: np.ndarray | None = None, delta: np.ndarray | None = None,
                  baseline_spp: int = 16) -> ImportanceMap:
    """An importance map from a given per-pixel cost array (synthetic maps, replays)."""
    cost = np.asarray(cost, dtype=np.float64)
    if cost.ndim != 2 or cost.size == 0:
        raise ValueError(f"a cost map must be a non-empty 2-D array, got shape {cost.shape}")
    if not np.all(np.isfinite(cost)) or np.any(cost < 0):
        raise ValueError("a cost map must be finite and non-negative")
    none = np.zeros(cost.shape, dtype=bool)
    return ImportanceMap(cost=cost, background=none if background is None else background,
                         delta=none if delta is None else delta, block=1, spp=0,
                         baseline_spp=baseline_spp, call_seconds=0.0, seconds=0.0)


def _call_seconds(scene: LoadedScene, spp: int, depth: int, seed: int) -> float:
    one = Rectangle(0, 0, 1, 1)
    scene.render(one, spp=spp, max_depth=depth, seed=seed)
    times = []
    for i in range(3):
        t0 = time.perf_counter()
        scene.render(one, spp=spp, max_depth=depth, seed=seed + 1 + i)
        times.append(time.perf_counter() - t0)
    return min(times)


def _masks(scene: LoadedScene, pixels: int) -> tuple[np.ndarray, np.ndarray]:
    scale = min(1.0, math.sqrt(pixels / (scene.width * scene.height)))
    w, h = max(1, round(scene.width * scale)), max(1, round(scene.height * scale))
    masks = scene.surface_masks(w, h)
    return _upsample(masks.background, scene.width, scene.height), _upsample(masks.delta, scene.width, scene.height)
