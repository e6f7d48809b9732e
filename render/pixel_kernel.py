"""One compiled kernel per (scene, max_depth, rr_depth) that renders any set of pixels.

Mitsuba's `mi.render` compiles the film crop's size and offset into its kernel, so every new
tile compiled a new kernel (about 0.9 s cold; a cold 16-task work compiled 32). Here each lane
carries its pixel as data: lane i renders a sample of the pixel in slot `slot[i]` of a table
gathered from the task's rectangles (any number of samples per pixel: a sample map is data
too), the seed, sample count and image width are opaque (never literals), and
every sample is splatted with the film's own reconstruction filter into one full-size
`mi.ImageBlock` whose size and offset are those of the whole image, the same for every task.
So the traced program, hence the kernel, depends only on the scene and the integrator: the
first pass of a scene compiles, every later task and pass reuses it (drjit's kernel cache).

Radiance comes from the scene's own integrator (`LoadedScene.integrator(max_depth, rr_depth)`,
its `sample()`), the position, aperture and time samples from the scene's own sampler, seeded
per pass. What is kept is exact sums (render/sample_sums.py), so the Master only adds.

Integrators that splat to the film themselves (the particle tracer, adjoint integrators) have no
per-pixel `sample()`: such a task is split by samples instead, its share of the work rendered as
samples over the whole image with the scene's own `mi.render` (`split_by_samples`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import threading
import time
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from magarro.ontology.rectangle import Rectangle
from magarro.render.sample_sums import CHANNELS, SampleSums

MAX_LANES = 1 << 24    # lanes per pass: bounded memory, any pass count reuses the kernel


def splits_by_samples(integrator) -> bool:
    """True for an integrator that splats to the film in its own render (no per-pixel sample)."""
    import mitsuba as mi

    return isinstance(integrator, mi.AdjointIntegrator) or "ptracer" in type(integrator).__name__.lower()


def pass_seed(seed: int, index: int) -> int:
    """A 32-bit seed per pass of one task (passes must not reuse the random numbers)."""
    digest = hashlib.sha256(f"{int(seed)}/{int(index)}".encode()).digest()
    return int.from_bytes(digest[:4], "little")


def pixel_table(rects: Sequence[Rectangle], width: int) -> np.ndarray:
    """Linear pixel indices (y * width + x) of every pixel of `rects`, row by row."""
    parts = []
    for r in rects:
        ys, xs = np.mgrid[r.y:r.y1, r.x:r.x1]
        parts.append((ys * width + xs).ravel())
    return np.concatenate(parts).astype(np.uint32) if parts else np.zeros(0, dtype=np.uint32)


def reach(filter_radius: float) -> int:
    """Pixels beyond a rectangle's edge that its samples' filter splats can touch."""
    return max(0, int(np.ceil(filter_radius + 0.5)))


@dataclass(frozen=True)
class KernelCount:
    """Kernels compiled (not served from drjit's in-memory cache) during a render, when drjit's
    kernel history is on; None when it is off (counting costs nothing, but stays opt-in)."""

    compiled: int
    launched: int


def kernel_history_on() -> None:
    import drjit as dr

    dr.set_flag(dr.JitFlag.KernelHistory, True)


_COUNTING = threading.RLock()


@contextlib.contextmanager
def kernels_built():
    """`with kernels_built() as built: render...`, then `built.compiled`: the kernels built in
    the block. drjit's history is one per process, so blocks that count are serialised (an
    agent renders one thing at a time; a prepare-scene and a pilot may overlap)."""
    kernel_history_on()
    with _COUNTING:
        count_kernels()
        holder = _Built()
        try:
            yield holder
        finally:
            counted = count_kernels()
            holder.compiled = counted.compiled if counted else 0


class _Built:
    compiled = 0


def count_kernels() -> KernelCount | None:
    """Kernels since the last call (and clears the history)."""
    import drjit as dr

    if not dr.flag(dr.JitFlag.KernelHistory):
        return None
    history = dr.kernel_history()
    kernels = [k for k in history if k.get("type") == dr.KernelType.JIT]
    compiled = sum(1 for k in kernels if not k.get("cache_hit", False))
    return KernelCount(compiled=compiled, launched=len(kernels))


def render_sums(scene, rects: Sequence[Rectangle], *, spp: int, seed: int, max_depth: int,
                rr_depth: int, lanes: int = MAX_LANES, weight: float = 1.0,
                counts: np.ndarray | None = None) -> SampleSums:
    """Sums of `spp` samples per pixel of `rects` through the scene's own integrator, over the
    rectangles' bounding box grown by the filter's reach. `scene` is a `LoadedScene`.

    `counts` (optional): samples of each pixel of `pixel_table(rects)`, in its order (a sample
    map expanded, agents/sample_map): pixel p gets counts[p] samples, `spp` is then the task's
    nominal samples (its mean) and only sets the weight. Counts below 2 are refused (the two
    halves need a sample each). A scene whose sampler is not `independent` stratifies by lane
    (lane // spp is its pixel): it renders the map's mean uniformly (`SampleSums.uniform_for`).

    `weight` times `spp` is the splat weight per unit area of the result: every sample of a
    pixel with n samples weighs weight * spp / n (uniform: `weight`), the even and odd halves
    a half each (an odd n gives their samples slightly different weights). A pixel near the
    edge between two tasks gathers samples of both; if their weight per unit area differed,
    its filter would lean to the denser side (a bias no sample count removes). So every task,
    and every pixel of a sample map, carries the same weight per unit area, and the Master
    scales whole passes by one number each (agents/master_composition)."""
    if not (np.isfinite(weight) and weight > 0):
        raise ValueError(f"weight must be finite and > 0, got {weight}")
    if spp < 1:
        raise ValueError(f"spp must be >= 1, got {spp}")
    if not rects:
        raise ValueError("no rectangle to render")
    width, height = scene.width, scene.height
    if width * height >= 1 << 31:
        raise ValueError(f"a {width}x{height} image has 2^31 pixels or more (the kernel's "
                         "pixel index keeps its top bit for the sample's half)")
    for r in rects:
        if not r.fits(width, height):
            raise ValueError(f"rectangle {r} lies outside the {width}x{height} image")
    table = pixel_table(rects, width)
    uniform_for = ""
    if counts is not None:
        counts = np.asarray(counts)
        if counts.shape != table.shape:
            raise ValueError(f"a sample map of {counts.size} pixels for {table.size} pixels")
        if counts.size and (counts.min() < 2 or counts.max() > 1 << 20):
            raise ValueError(f"samples per pixel must lie in [2, {1 << 20}], got "
                             f"{int(counts.min())}..{int(counts.max())}")
        if scene.variant.startswith("scalar") or not _independent(scene):
            uniform_for = ("scalar variant" if scene.variant.startswith("scalar")
                           else f"sampler {_sampler_name(scene)}")
            mean = max(1, int(round(float(counts.mean()))))
            weight, spp, counts = weight * spp / mean, mean, None   # the same density
    if scene.variant.startswith("scalar"):
        sums = _render_sums_scalar(scene, rects, spp=spp, seed=seed, max_depth=max_depth,
                                   rr_depth=rr_depth, weight=weight)
        return dataclasses.replace(sums, uniform_for=uniform_for, density=weight * spp,
                                   samples=spp * len(table))
    integrator = scene.integrator(max_depth, rr_depth)
    if splits_by_samples(integrator):
        return split_by_samples(scene, rects, spp=spp, seed=seed, max_depth=max_depth,
                                rr_depth=rr_depth)
    started = time.perf_counter()
    x0, y0 = min(r.x for r in rects), min(r.y for r in rects)
    x1, y1 = max(r.x1 for r in rects), max(r.y1 for r in rects)
    region = Rectangle(x0, y0, x1 - x0, y1 - y0).grown(reach(scene.filter_radius), width, height)
    total, dropped, index = None, 0, 0
    density = weight * spp
    with scene.whole_film():
        for launch in _launches(scene, table, counts, spp, lanes):
            n = launch.totals
            even = density / (2 * np.ceil(n / 2))
            odd = np.where(n >= 2, density / (2 * np.maximum(n // 2, 1)), 0.0)
            even = np.where(n >= 2, even, density)          # one sample: all in the even half
            block, bad = _pass(scene, integrator, launch, even.astype(np.float32),
                               odd.astype(np.float32), pass_seed(seed, index), spp, region)
            total = block if total is None else total + block
            dropped += bad
            index += 1
    samples = int(counts.sum()) if counts is not None else spp * len(table)
    return SampleSums(region=region, data=total.astype(np.float32), width=width, height=height,
                      spp=spp, seconds=time.perf_counter() - started, dropped=dropped,
                      uniform_for=uniform_for, density=density, samples=samples)


def _independent(scene) -> bool:
    return _sampler_name(scene) == "IndependentSampler"


def _sampler_name(scene) -> str:
    return scene.sensor.sampler().class_name()   # Python sees every sampler as `Sampler`


@dataclass(frozen=True, eq=False)
class _Launch:
    """One kernel launch: `pixels` (linear indices), each with `per_lane` consecutive lanes
    this launch, its samples numbered from `first`; `totals` its samples over all launches;
    `sampler_count` what the scene's sampler is told (the lanes per pixel, when uniform)."""

    pixels: np.ndarray
    per_lane: np.ndarray
    first: np.ndarray
    totals: np.ndarray
    sampler_count: int


def _launches(scene, table: np.ndarray, counts: np.ndarray | None, spp: int, lanes: int):
    """The launches of a render: pixels in chunks of at most `lanes`, each pixel's samples
    split over the chunk's launches nearly equally, so that a launch has about `lanes` lanes.
    Uniform (no `counts`): every pixel the same count per launch, as the scene's sampler rounds
    it (a stratified sampler may), so its strata are a pixel's lanes."""
    rows = max(1, lanes // 2)
    for start in range(0, len(table), rows):
        pixels = table[start:start + rows]
        if counts is None:
            per = max(1, min(spp, lanes // max(1, len(pixels))))
            sizes, done = [], 0
            while done < spp:
                n = _sampler_count(scene, min(per, spp - done))
                sizes.append(n)
                done += n
            total = np.full(len(pixels), sum(sizes), dtype=np.int64)
            first = 0
            for n in sizes:
                yield _Launch(pixels=pixels, per_lane=np.full(len(pixels), n, dtype=np.int64),
                              first=np.full(len(pixels), first, dtype=np.int64), totals=total,
                              sampler_count=n)
                first += n
            continue
        n = counts[start:start + rows].astype(np.int64)
        m = max(1, -(-int(n.sum()) // lanes))
        first = np.zeros_like(n)
        for j in range(m):
            part = n // m + (j < n % m)
            keep = part > 0
            if keep.any():
                yield _Launch(pixels=pixels[keep], per_lane=part[keep], first=first[keep],
                              totals=n[keep], sampler_count=max(1, int(part.max())))
            first = first + part


def _aligned(array: np.ndarray, dtype=None) -> np.ndarray:
    """`array` in 64-byte aligned memory. drjit reads a numpy array in place, and a per-lane
    input's load is compiled with the buffer's alignment: numpy's own (16 bytes, sometimes 64)
    made the same launch compile one of two kernels at random."""
    array = np.ascontiguousarray(array, dtype=dtype or array.dtype)
    buffer = np.empty(array.nbytes + 64, dtype=np.uint8)
    offset = -buffer.ctypes.data % 64
    out = buffer[offset:offset + array.nbytes].view(array.dtype)
    out[:] = array.ravel()
    return out


def _sampler_count(scene, n: int) -> int:
    sampler = scene.sensor.sampler().fork()
    sampler.set_sample_count(n)
    return int(sampler.sample_count())


def sample_share(rects: Sequence[Rectangle], spp: int, width: int, height: int) -> int:
    """Samples per pixel of the whole image that carry the same work as `spp` samples of the
    pixels of `rects` (at least 1)."""
    area = sum(r.size for r in rects)
    return max(1, round(spp * area / (width * height)))


def split_by_samples(scene, rects: Sequence[Rectangle], *, spp: int, seed: int, max_depth: int,
                     rr_depth: int) -> SampleSums:
    """A task of an integrator that splats to the film (the particle tracer: its light paths
    land anywhere on the film, there is no per-pixel sample to gather): its share of the work
    as samples over the whole image, rendered by the scene's own `mi.render` in two halves with
    their own seeds, as sums over the whole image (weight = samples). Tasks' sums add into the
    mean of independent whole images. The sample weight is 1: every task's samples cover the
    film alike, so no density differs between tasks."""
    share = sample_share(rects, spp, scene.width, scene.height)
    sums = _render_sums_scalar(scene, [Rectangle(0, 0, scene.width, scene.height)], spp=share,
                               seed=seed, max_depth=max_depth, rr_depth=rr_depth)
    return SampleSums(region=sums.region, data=sums.data, width=sums.width, height=sums.height,
                      spp=spp, seconds=sums.seconds, split_by_samples=share)


def _render_sums_scalar(scene, rects, *, spp, seed, max_depth, rr_depth, weight=1.0) -> SampleSums:
    """The scalar variant has no vectorised kernel: each rectangle is a film crop through
    `mi.render` (pixels trimmed to the rectangle), written as sums with weight = spp; the halves
    are two renders of spp/2 (and spp - spp/2) samples with their own seeds."""

    started = time.perf_counter()
    x0, y0 = min(r.x for r in rects), min(r.y for r in rects)
    x1, y1 = max(r.x1 for r in rects), max(r.y1 for r in rects)
    region = Rectangle(x0, y0, x1 - x0, y1 - y0).grown(reach(scene.filter_radius), scene.width, scene.height)
    data = np.zeros((region.height, region.width, CHANNELS), dtype=np.float32)
    for i, r in enumerate(rects):
        at = (slice(r.y - region.y, r.y1 - region.y), slice(r.x - region.x, r.x1 - region.x))
        for half, n in ((0, spp - spp // 2), (4, spp // 2)):
            if n == 0:
                continue
            pixels = scene.render(r, spp=n, max_depth=max_depth, seed=pass_seed(seed, 2 * i + half // 4),
                                  rr_depth=rr_depth)
            pixels = np.where(np.isfinite(pixels), pixels, 0.0)
            for into in {0, half}:     # all samples, and the odd half again
                data[at + (slice(into, into + 3),)] += pixels * n * weight
                data[at + (into + 3,)] += n * weight
    return SampleSums(region=region, data=data, width=scene.width, height=scene.height, spp=spp,
                      seconds=time.perf_counter() - started)


def _half_gap(filter_radius: float) -> int:
    """Rows between the two halves' images in one block: no splat of one reaches the other."""
    return 2 * reach(filter_radius) + 2


def _pass(scene, integrator, launch: _Launch, even: np.ndarray, odd: np.ndarray, seed: int,
          total_spp: int, region: Rectangle):
    """One kernel launch of `launch`: lane i renders a sample of pixel `slot[i]`, weighted
    `even` or `odd` (per pixel) by the half it falls in (its pixel's odd-numbered samples are
    the odd half). Pixels, slots and weights are data, so any layout of samples reuses the one
    kernel.
    (sums over `region`, dropped)."""
    import drjit as dr
    import mitsuba as mi

    mi_scene, sensor = scene.mi_scene, scene.sensor
    film = sensor.film()
    width, height = scene.width, scene.height
    per_lane = launch.per_lane
    lanes = int(per_lane.sum())
    starts = np.concatenate(([0], np.cumsum(per_lane)[:-1]))
    slots = np.repeat(np.arange(len(per_lane), dtype=np.uint32), per_lane)
    # A pixel's samples numbered first..first+p-1 over its launches: those of odd number are
    # the odd half. Within a launch the pixel's even-half lanes come first and its odd-half
    # lanes after them (the same counts as by parity), so neighbouring lanes splat into the
    # same half and the block's coalesced writes stay together. One gather brings the pixel
    # and the lane where its odd half starts, a second the pixel's (even, odd) weights.
    # (Five gathers a lane cost about 3% of a pass.)
    first, p = launch.first, per_lane
    odd_count = (first + p) // 2 - first // 2
    packed = np.stack([launch.pixels.astype(np.int64), starts + p - odd_count], axis=1).astype(np.uint32)
    weights = np.stack([even, odd], axis=1).astype(np.float32).ravel()
    sampler = sensor.sampler().fork()
    sampler.set_sample_count(launch.sampler_count)
    sampler.seed(dr.opaque(mi.UInt32, seed), lanes)
    slot = mi.UInt32(_aligned(slots))
    entry = dr.gather(mi.Point2u, mi.UInt32(_aligned(packed.ravel())), slot)
    pixel = entry.x
    row = pixel // dr.opaque(mi.UInt32, width)
    column = pixel - row * dr.opaque(mi.UInt32, width)
    position = mi.Vector2f(mi.Float(column), mi.Float(row)) + sampler.next_2d()
    aperture = sampler.next_2d() if sensor.needs_aperture_sample() else mi.Point2f(0.5)
    shutter = sensor.shutter_open()
    if sensor.shutter_open_time() > 0:
        shutter = shutter + sampler.next_1d() * sensor.shutter_open_time()
    wavelength = sampler.next_1d() if mi.is_spectral else mi.Float(0.5)
    uv = mi.Point2f(position.x / dr.opaque(mi.Float, width), position.y / dr.opaque(mi.Float, height))
    ray, weight = sensor.sample_ray_differential(shutter, wavelength, uv, aperture)
    # As mi.render does: differentials shrink with the samples of the whole task (texture filter).
    ray.scale_differential(dr.rsqrt(dr.opaque(mi.Float, max(1, total_spp))))
    radiance, _valid, _aovs = integrator.sample(mi_scene, sampler, ray, None, True)
    rgb = mi.Color3f(weight * radiance) if mi.is_rgb else mi.srgb_to_xyz(weight * radiance)
    if mi.is_spectral:
        rgb = mi.xyz_to_srgb(mi.spectrum_to_srgb(weight * radiance, ray.wavelengths))
    good = dr.isfinite(rgb.x) & dr.isfinite(rgb.y) & dr.isfinite(rgb.z)
    rgb = dr.select(good, rgb, 0.0)
    # The sample's half (above): any fixed split gives independent halves; this one makes them
    # equal in size (within one sample). The odd half is splatted into a
    # second copy of the image below the first (a gap of rows wider than the filter between
    # them), so every sample is one 4-channel splat: an 8-channel block (all samples, then the
    # odd ones again) cost 15-19% more CPU a sample than plain Mitsuba's film, this 3%.
    lane = dr.arange(mi.UInt32, lanes)
    is_odd = lane >= entry.y
    pair = dr.gather(mi.Point2f, mi.Float(_aligned(weights)), slot)
    k = dr.select(is_odd, pair.y, pair.x)
    gap = _half_gap(film.rfilter().radius())
    below = dr.select(is_odd, dr.opaque(mi.Float, height + gap), 0.0)
    block = mi.ImageBlock(size=mi.ScalarVector2u(width, 2 * height + gap),
                          offset=mi.ScalarPoint2i(0, 0), channel_count=4, rfilter=film.rfilter(),
                          border=False)
    rgb = rgb * k
    block.put(mi.Point2f(position.x, position.y + below), [rgb.x, rgb.y, rgb.z, k])
    tensor = block.tensor()
    bad = dr.count(~good)
    dr.eval(tensor, bad)
    # Only the region is read back (the block is the whole image, the same for every task, so
    # its size and offset stay out of the kernel): a full-size copy cost 95 ms a pass at 640x480.
    full = np.asarray(tensor).reshape(2 * height + gap, width, 4)
    even = full[:height][region.slices]
    odd = full[height + gap:][region.slices]
    data = np.empty((region.height, region.width, CHANNELS), dtype=np.float64)
    data[..., :4] = even
    data[..., :4] += odd
    data[..., 4:] = odd
    return data, int(bad[0]) if hasattr(bad, "__len__") else int(bad)
