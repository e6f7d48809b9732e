"""A deterministic per-pixel cost estimate: trace cheap paths and count what they do.

Each sample's path is traced the way Mitsuba's path tracer goes (BSDF sampling, Russian
roulette from `rr_depth` with the same survival rule, at most `max_depth` vertices), and its cost
is a weighted sum over its ray queries (`CostWeights`): 1 per surface hit, `MISS` per ray that
leaves the scene, `SHADOW_RAY` per shadow ray (emitter sampling at every non-specular vertex),
and `DENSE_MESH x log2(faces) / 16` more for a hit on a mesh of 1000 faces or more, whose BVH is
deeper (counting bounces alone correlated only 0.65-0.72 with measured tile cost: it misses a
dense mesh; docs/measured-facts.md#mitsuba-391-and-drjit-150).
Glass and mirrors keep paths alive, background pixels stop after one query.

Works in the vectorised variants (llvm, cuda), one evaluated step per bounce.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# Relative costs fitted here (non-negative least squares of measured 16x16 tile times at 256 spp
# of `hetero` 96x80 and `cornell` 64x64 on the counts): a missed ray ~0, a shadow ray ~0.18 of a
# hit with shading, a hit on the 100k-face mesh ~8 more. Rounded, a little towards the mean.
SHADOW_RAY = 0.25
MISS = 0.1
DENSE_MESH = 6.0
DENSE_MESH_DIVISOR = 16.0
DENSE_MESH_FACES = 1000


@dataclass(frozen=True, eq=False)
class PathCounts:
    """Mean ray queries per sample of each pixel, by kind: missed rays, surface hits, shadow rays
    (emitter sampling at non-specular vertices) and hits on dense meshes weighted log2(faces)/16."""

    misses: np.ndarray
    hits: np.ndarray
    shadows: np.ndarray
    dense: np.ndarray

    def cost(self, weights: "CostWeights | None" = None) -> np.ndarray:
        w = weights or CostWeights()
        return w.miss * self.misses + w.hit * self.hits + w.shadow * self.shadows + w.dense * self.dense


@dataclass(frozen=True)
class CostWeights:
    """Relative cost of each kind of ray query (a hit, with its shading, is 1)."""

    miss: float = MISS
    hit: float = 1.0
    shadow: float = SHADOW_RAY
    dense: float = DENSE_MESH


MAP_DEPTH = 8


def path_counts(mi_scene, sensor, width: int, height: int, *, spp: int, max_depth: int, rr_depth: int,
                seed: int = 0, reduce: str = "mean") -> PathCounts:
    """Ray-query counts per sample of every pixel of a `width` x `height` grid over the image:
    the mean over a pixel's `spp` paths, or ("max") the counts of its dearest path (by the
    default weights): a SIMD packet of the pixel kernel runs until its last lane ends, and
    its lanes are one pixel's samples."""
    if reduce not in ("mean", "max"):
        raise ValueError(f"path counts reduce by 'mean' or 'max', got {reduce!r}")
    import drjit as dr
    import mitsuba as mi

    n = width * height * spp
    pixel = np.repeat(np.arange(width * height), spp)
    rng = np.random.default_rng(seed)
    u = ((pixel % width) + rng.random(n)) / width
    v = ((pixel // width) + rng.random(n)) / height
    sampler = mi.load_dict({"type": "independent"})
    sampler.seed(seed, n)
    ray, _ = sensor.sample_ray(0.0, 0.5, mi.Point2f(mi.Float(u), mi.Float(v)), mi.Point2f(0.5, 0.5))
    dense = [(mi.ShapePtr(shape), math.log2(shape.face_count()) / DENSE_MESH_DIVISOR)
             for shape in mi_scene.shapes() if shape.is_mesh() and shape.face_count() >= DENSE_MESH_FACES]
    zeros = np.zeros(n)
    misses, hits, shadows, dense_hits = (mi.Float(zeros) for _ in range(4))
    throughput = mi.Spectrum(1.0)
    active = mi.Bool(np.ones(n, dtype=bool))
    context = mi.BSDFContext()
    # Each bounce is one more traced and compiled kernel, so the cost grew with the depth (2 s
    # at 16, 70 s at 32): capped at MAP_DEPTH, the paper's depth (hetero 320x240 here: 3.7 s at
    # depth 8, 5.7 s at 65 with a cap of 12). Roulette has ended most paths by then; what the
    # map ranks is where paths are long, which the first bounces already tell.
    depth_limit = min(max_depth if max_depth > 0 else MAP_DEPTH, MAP_DEPTH)
    for depth in range(depth_limit):
        si = mi_scene.ray_intersect(ray, active)
        hit = active & si.is_valid()
        misses += dr.select(active & ~hit, 1.0, 0.0)
        hits += dr.select(hit, 1.0, 0.0)
        for pointer, extra in dense:
            dense_hits += dr.select(hit & (si.shape == pointer), extra, 0.0)
        if depth + 1 >= depth_limit:
            break
        bsdf = si.bsdf(ray)
        smooth = mi.has_flag(bsdf.flags(), mi.BSDFFlags.Smooth)
        shadows += dr.select(hit & smooth, 1.0, 0.0)
        sample, weight = bsdf.sample(context, si, sampler.next_1d(hit), sampler.next_2d(hit), hit)
        throughput *= weight
        active = hit & (sample.pdf > 0) & (dr.max(throughput) > 0)
        if depth + 1 >= rr_depth:
            survive = dr.minimum(dr.max(throughput) * dr.square(sample.eta), 0.95)
            alive = sampler.next_1d(active) < survive
            throughput = dr.select(alive, throughput / survive, throughput)
            active &= alive
        ray = si.spawn_ray(si.to_world(sample.wo))
        dr.eval(misses, hits, shadows, dense_hits, throughput, active, ray)
        if not dr.any(active):
            break
    lanes = [np.array(a, dtype=np.float64).reshape(height * width, spp)
             for a in (misses, hits, shadows, dense_hits)]
    if reduce == "max":
        w = CostWeights()
        dearest = np.argmax(w.miss * lanes[0] + w.hit * lanes[1] + w.shadow * lanes[2]
                            + w.dense * lanes[3], axis=1)[:, None]
        parts = [np.take_along_axis(a, dearest, axis=1)[:, 0] for a in lanes]
    else:
        parts = [a.mean(axis=1) for a in lanes]
    return PathCounts(*(a.reshape(height, width) for a in parts))
