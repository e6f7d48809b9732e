"""A deterministic per-pixel cost estimate: trace cheap paths and count what they do.

Each sample's path is traced the way Mitsuba's path tracer goes (BSDF sampling, Russian
roulette from `rr_depth` with the same survival rule, at most `max_depth` vertices), and its cost
is the sum over its ray queries: 1 per intersection, `SHADOW_RAY` per shadow ray (emitter sampling
at every non-specular vertex), and an extra `log2(faces) / DENSE_MESH_DIVISOR` for hitting a
mesh, whose BVH is deeper (DESIGN section 6: counting bounces alone misses a dense mesh).
Glass and mirrors keep paths alive, background pixels stop after one query.

Works in the vectorised variants (llvm, cuda), one evaluated step per bounce.
"""

from __future__ import annotations

import math

import numpy as np

SHADOW_RAY = 0.5
DENSE_MESH_DIVISOR = 16.0
DENSE_MESH_FACES = 1000


def path_cost(mi_scene, sensor, width: int, height: int, *, spp: int, max_depth: int, rr_depth: int,
              seed: int = 0) -> np.ndarray:
    """Mean cost per sample of every pixel of a `width` x `height` grid over the image."""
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
    cost = mi.Float(0.0) * mi.Float(np.zeros(n))
    throughput = mi.Spectrum(1.0)
    active = mi.Bool(np.ones(n, dtype=bool))
    context = mi.BSDFContext()
    depth_limit = max_depth if max_depth > 0 else 64
    for depth in range(depth_limit):
        si = mi_scene.ray_intersect(ray, active)
        cost += dr.select(active, 1.0, 0.0)
        hit = active & si.is_valid()
        for pointer, extra in dense:
            cost += dr.select(hit & (si.shape == pointer), extra, 0.0)
        if depth + 1 >= depth_limit:
            break
        bsdf = si.bsdf(ray)
        smooth = mi.has_flag(bsdf.flags(), mi.BSDFFlags.Smooth)
        cost += dr.select(hit & smooth, SHADOW_RAY, 0.0)
        sample, weight = bsdf.sample(context, si, sampler.next_1d(hit), sampler.next_2d(hit), hit)
        throughput *= weight
        active = hit & (sample.pdf > 0) & (dr.max(throughput) > 0)
        if depth + 1 >= rr_depth:
            survive = dr.minimum(dr.max(throughput) * dr.square(sample.eta), 0.95)
            alive = sampler.next_1d(active) < survive
            throughput = dr.select(alive, throughput / survive, throughput)
            active &= alive
        ray = si.spawn_ray(si.to_world(sample.wo))
        dr.eval(cost, throughput, active, ray)
        if not dr.any(active):
            break
    values = np.array(cost, dtype=np.float64)
    return values.reshape(height * width, spp).mean(axis=1).reshape(height, width)
