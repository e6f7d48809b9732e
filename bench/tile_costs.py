"""Measured per-tile render costs, and the rectangles of the scheduling baselines.

`measure_cost_map` renders the image as a grid of equal `block` x `block` tiles on one drjit
thread (the set-up of one render agent), warm, and turns each block's seconds, less the fixed
per-call cost `a` (a tiny tile's time), into seconds per pixel of the rectangle actually
rendered. `CostMap.seconds(rect)` is then `a` plus the density summed over the rect grown by the
margin: a model of any tile's cost at the baseline settings, checked against direct
measurements of the partitions' tiles (`measure_tiles`).

`path="kernel"` (the default) times what a render agent runs since issue 10: the scene's
pixel kernel (`LoadedScene.render_sums`: two compiled kernels, uniform and sample-map launches, samples
only over the rect's own pixels: margin 0). `path="crop"` times the tile path before it
(`LoadedScene.render`: a film crop through `mi.render`, grown by the filter margin; each crop
size compiles a kernel, so every block is rendered once untimed first).

Schemes (pure): `equal_tiles(width, height, size)` (Mitsuba 0.6's network renderer and
Flamenco: many small equal blocks pulled by idle workers), `equal_strips(width, height, n)`.
"""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass

import numpy as np

from magarro.ontology.rectangle import Rectangle


@dataclass(frozen=True, kw_only=True, eq=False)
class CostMap:
    density: np.ndarray         # seconds per pixel, (height, width)
    fixed: float                # seconds per render call
    margin: int                 # filter margin of the scene (crops are grown by it)
    block: int

    def seconds(self, rect: Rectangle) -> float:
        h, w = self.density.shape
        g = rect.grown(self.margin, w, h)
        return self.fixed + float(self.density[g.y:g.y1, g.x:g.x1].sum())

    def total(self) -> float:
        return float(self.density.sum())


def equal_tiles(width: int, height: int, size: int) -> list[Rectangle]:
    """Row-major equal blocks of `size` pixels (the last row and column may be smaller)."""
    if size < 1 or width < 1 or height < 1:
        raise ValueError(f"need positive sizes, got {width}x{height} blocks of {size}")
    return [Rectangle(x, y, min(size, width - x), min(size, height - y))
            for y in range(0, height, size) for x in range(0, width, size)]


def equal_strips(width: int, height: int, n: int) -> list[Rectangle]:
    """`n` horizontal strips of (nearly) equal height covering the image."""
    if n < 1 or n > height:
        raise ValueError(f"cannot cut {height} rows into {n} strips")
    cuts = [round(i * height / n) for i in range(n + 1)]
    return [Rectangle(0, cuts[i], width, cuts[i + 1] - cuts[i]) for i in range(n)]


PATHS = ("kernel", "crop")


def _timed(scene, rect: Rectangle, *, spp: int, max_depth: int, seed: int, path: str) -> float:
    t0 = time.perf_counter()
    if path == "kernel":
        # at least 2 samples: the kernel's two halves need one each
        scene.render_sums([rect], spp=max(2, spp), seed=seed, max_depth=max_depth,
                          rr_depth=scene.baseline.rr_depth)
    else:
        scene.render(rect, spp=spp, max_depth=max_depth, seed=seed)
    return time.perf_counter() - t0


def _check_path(path: str) -> None:
    if path not in PATHS:
        raise ValueError(f"unknown render path {path!r} (one of {', '.join(PATHS)})")


def measure_cost_map(scene, *, spp: int, max_depth: int, block: int = 8, repeats: int = 1,
                     path: str = "kernel") -> CostMap:
    """Needs drjit's thread count set by the caller (one thread: one render agent)."""
    _check_path(path)
    margin = scene.filter_margin if path == "crop" else 0
    tiles = equal_tiles(scene.width, scene.height, block)
    tiny = Rectangle(0, 0, 1, 1)
    for _ in range(2):
        _timed(scene, tiny, spp=1, max_depth=max_depth, seed=1, path=path)
    fixed = statistics.median(_timed(scene, tiny, spp=1, max_depth=max_depth, seed=2 + i, path=path)
                              for i in range(5))
    density = np.zeros((scene.height, scene.width))
    for k, r in enumerate(tiles):
        g = r.grown(margin, scene.width, scene.height)
        if path == "crop":
            # crop offset and size are compiled into the kernel: the first render of each
            # block compiles (or loads from drjit's disk cache), the second is timed
            _timed(scene, r, spp=spp, max_depth=max_depth, seed=7, path=path)
        seconds = min(_timed(scene, r, spp=spp, max_depth=max_depth, seed=100 + k * 7 + i, path=path)
                      for i in range(repeats))
        # the block's share (its own pixels) of the rectangle rendered with its margin
        density[r.y:r.y1, r.x:r.x1] = max(0.0, seconds - fixed) / g.size
    return CostMap(density=density, fixed=fixed, margin=margin, block=block)


def measure_tiles(scene, rects: list[Rectangle], *, spp: int, max_depth: int,
                  path: str = "kernel") -> list[float]:
    """Seconds of each rectangle at the given settings, warm (a first render compiles its crop
    on the crop path, and the uniform kernel on the first call of the kernel path)."""
    _check_path(path)
    out = []
    for k, r in enumerate(rects):
        if path == "crop" or k == 0:
            _timed(scene, r, spp=spp, max_depth=max_depth, seed=3, path=path)
        out.append(_timed(scene, r, spp=spp, max_depth=max_depth, seed=500 + k, path=path))
    return out
