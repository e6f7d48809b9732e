"""Two compiled kernels per (scene, max_depth, rr_depth) that render any set of pixels.

Mitsuba's `mi.render` compiles the film crop's size and offset into its kernel, so every new
tile compiled a new kernel (about 0.9 s cold; a cold 16-task work compiled 32). Here each lane
carries its pixel as data and the seed, sample counts, rectangle and image size are opaque
(never literals); every sample is splatted with the film's own reconstruction filter into one
full-size `mi.ImageBlock` whose size and offset are those of the whole image, the same for
every task. So the traced program, hence the kernel, depends only on the scene and the
integrator: a scene's first render compiles, every later task and pass reuses it (drjit's
kernel cache). There are two: a uniform launch (every pixel the same samples) finds a lane's
pixel and half by arithmetic, a sample map's lanes read theirs from one uint32 a lane
(`build_kernels` compiles both ahead of a work).

What a sample costs beyond plain Mitsuba's is what the kernel does per lane, and it was
measured: a gather a lane (a slot table, a weight table before the path) cost 1-3% of a pass
each; values live across the integrator's loop are saved around its calls, so only the splat
position is (the weight is read back from it after the path); and the film's coalesced splat
adds one atomic per distinct (pixel, half) in a packet of lanes (and loops over the packet's
lanes when there are several), so a pixel's samples stay in one launch and a map's lanes of
one pixel and half fill whole packets where they can.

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

MAX_LANES = 1 << 24    # lanes per launch of a sample map (a 4-byte slot each): bounded memory
UNIFORM_LANES = 1 << 28   # lanes per uniform launch: no per-lane memory, fewer launches
PACKET = 16    # lanes of a SIMD packet (AVX-512; a multiple of AVX2's 8)
MAX_PER_PIXEL = 1 << 20   # lanes of one pixel in a uniform launch (its slot exact in float64)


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
    """Kernels compiled (not served from drjit's caches: in memory, or on disk, where any
    process of the machine may have left it) during a render, when drjit's kernel history is
    on; None when it is off (counting costs nothing, but stays opt-in). How many a render
    compiles depends on the scenes alive and on the thread
    (docs/measured-facts.md#mitsuba-391-and-drjit-150)."""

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
                rr_depth: int, lanes: int | None = None, weight: float = 1.0,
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
    if width > 0xFFFF or height > 0x7FFF or \
            width * (2 * height + _half_gap(scene.filter_radius)) >= 1 << 32:
        raise ValueError(f"a {width}x{height} image is too large for the pixel kernel (a "
                         "lane's pixel has 16 bits of x and 15 of y, its block 2^32 entries)")
    for r in rects:
        if not r.fits(width, height):
            raise ValueError(f"rectangle {r} lies outside the {width}x{height} image")
    for i, a in enumerate(rects):
        for b in rects[i + 1:]:
            if a.x < b.x1 and b.x < a.x1 and a.y < b.y1 and b.y < a.y1:
                raise ValueError(f"rectangles {a} and {b} overlap (a pixel's samples are "
                                 "weighted by its count: give it once)")
    pixels = sum(r.size for r in rects)
    uniform_for = ""
    if counts is not None:
        counts = np.asarray(counts)
        if counts.shape != (pixels,):
            raise ValueError(f"a sample map of {counts.size} pixels for {pixels} pixels")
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
                                   samples=spp * pixels)
    integrator = scene.integrator(max_depth, rr_depth)
    if splits_by_samples(integrator):
        return split_by_samples(scene, rects, spp=spp, seed=seed, max_depth=max_depth,
                                rr_depth=rr_depth)
    started = time.perf_counter()
    x0, y0 = min(r.x for r in rects), min(r.y for r in rects)
    x1, y1 = max(r.x1 for r in rects), max(r.y1 for r in rects)
    box = Rectangle(x0, y0, x1 - x0, y1 - y0)
    region = box.grown(reach(scene.filter_radius), width, height)
    density = weight * spp
    if counts is None:
        launches = _uniform_launches(scene, rects, spp, lanes or UNIFORM_LANES, density)
        weights = None
    else:
        table = pixel_table(rects, width)
        launches = _map_launches(table, counts, lanes or MAX_LANES, width)
        weights = _weight_table(table, counts, density, box, width)
    with scene.whole_film():
        kernel = _Kernel(scene, integrator, box, weights, total_spp=spp)
        for index, launch in enumerate(launches):
            kernel.launch(launch, pass_seed(seed, index))
        data = kernel.sums(region)
    samples = int(counts.sum()) if counts is not None else sum(
        launch.lanes for launch in launches)
    return SampleSums(region=region, data=data, width=width, height=height,
                      spp=spp, seconds=time.perf_counter() - started, dropped=kernel.dropped,
                      uniform_for=uniform_for, density=density, samples=samples)


def build_kernels(scene, *, max_depth: int, rr_depth: int) -> int:
    """Compiles the two kernels of (max_depth, rr_depth) (uniform and sample map) ahead of a
    work; the kernels compiled (0 when cached). Inside a `kernels_built` block use
    `warm_kernels` (a nested count would take these kernels from the outer one)."""
    with kernels_built() as built:
        warm_kernels(scene, max_depth=max_depth, rr_depth=rr_depth)
    return built.compiled


def warm_kernels(scene, *, max_depth: int, rr_depth: int) -> None:
    """Renders two pixels, two samples each, uniformly and as a map (a launch of one lane
    would build a kernel of its own: drjit makes a one-element array a scalar)."""
    pair = [Rectangle(0, 0, min(2, scene.width), 1)]
    scene.render_sums(pair, spp=2, seed=0, max_depth=max_depth, rr_depth=rr_depth)
    if not scene.variant.startswith("scalar"):
        scene.render_sums(pair, spp=2, seed=1, max_depth=max_depth, rr_depth=rr_depth,
                          counts=np.full(pair[0].size, 2))


def _independent(scene) -> bool:
    return _sampler_name(scene) == "IndependentSampler"


def _sampler_name(scene) -> str:
    return scene.sensor.sampler().class_name()   # Python sees every sampler as `Sampler`


@dataclass(frozen=True, eq=False)
class _Uniform:
    """A uniform launch: pixels `start`.. of `rect` (row by row), `per` lanes each, their
    samples numbered from `first`; `even` and `odd` the splat weight of a sample of each half.
    A lane's pixel and sample are arithmetic (lane // per): no per-lane memory, no gather."""

    rect: Rectangle
    start: int
    pixels: int
    per: int
    first: int
    even: float
    odd: float

    @property
    def lanes(self) -> int:
        return self.pixels * self.per


@dataclass(frozen=True, eq=False)
class _Mapped:
    """A launch of a sample map: `lane_pixels`, one uint32 a lane: the pixel's x (bits 0-15),
    y (16-30) and the sample's half (bit 31), a pixel's even-half lanes before its odd ones;
    the weights come from the render's weight table (`_weight_table`)."""

    lane_pixels: np.ndarray
    sampler_count: int

    @property
    def lanes(self) -> int:
        return len(self.lane_pixels)


def _half_weights(n: int, density: float) -> tuple[float, float]:
    """(even, odd) splat weight of a sample of a pixel with n samples: density / n a sample,
    the halves a half each (one sample: all in the even half)."""
    if n < 2:
        return density, 0.0
    return density / (2 * -(-n // 2)), density / (2 * (n // 2))


def _odd_count(first, count):
    """Of samples first..first+count-1 (numbered per pixel over its launches), the odd ones."""
    return (first + count) // 2 - first // 2


def _uniform_launches(scene, rects: Sequence[Rectangle], spp: int, lanes: int,
                      density: float) -> list[_Uniform]:
    """Each rectangle's pixels in chunks of at most `lanes` lanes, each pixel's samples split
    over the chunk's launches nearly equally, every pixel the same count per launch, as the
    scene's sampler rounds it (a stratified sampler may), so its strata are a pixel's lanes."""
    launches = []
    rows = max(1, lanes // 2)
    for rect in rects:
        for start in range(0, rect.size, rows):
            pixels = min(rows, rect.size - start)
            per = max(1, min(spp, lanes // pixels, MAX_PER_PIXEL))
            counts, done = [], 0
            while done < spp:
                counts.append(_sampler_count(scene, min(per, spp - done)))
                done += counts[-1]
            even, odd = _half_weights(done, density)
            first = 0
            for n in counts:
                launches.append(_Uniform(rect=rect, start=start, pixels=pixels, per=n,
                                         first=first, even=even, odd=odd))
                first += n
    return launches


def _map_launches(table: np.ndarray, counts: np.ndarray, lanes: int,
                  width: int) -> list[_Mapped]:
    """The pixels of `table` in chunks of whole pixels of at most `lanes` lanes (a pixel's
    samples in one launch: its runs of lanes of one half are as long as they can be, and a
    packet of lanes that splats to one pixel and half coalesces into one atomic add; cornell
    640x480, 128 samples a pixel in 3 launches of 43 each cost 1.17x plain's CPU a sample).
    A pixel of more than `lanes` samples is split over launches nearly equally."""
    launches = []
    xy = ((table // width) << 16 | table % width).astype(np.uint32)
    n = counts.astype(np.int64)
    ends = np.cumsum(n)
    start = 0
    while start < len(n):
        before = int(ends[start - 1]) if start else 0
        stop = max(start + 1, int(np.searchsorted(ends, before + lanes, side="right")))
        chunk, pixels = n[start:stop], xy[start:stop]
        m = max(1, -(-int(chunk.sum()) // lanes))
        first = np.zeros_like(chunk)
        for j in range(m):
            part = chunk // m + (j < chunk % m)
            keep = part > 0
            if keep.any():
                launches.append(_Mapped(
                    lane_pixels=_lane_pixels(pixels[keep], part[keep], first[keep]),
                    sampler_count=max(1, int(part.max()))))
            first = first + part
        start = stop
    return launches


def _lane_pixels(xy: np.ndarray, per_lane: np.ndarray, first: np.ndarray) -> np.ndarray:
    """One uint32 a lane (`_Mapped`), 64-byte aligned: pixel i's `per_lane[i]` lanes in two
    runs, its even-half lanes (its samples of even number, counted from first[i]), then the
    odd ones with bit 31 set. Each run's whole packets of `PACKET` lanes come first, in
    order, the rest of the runs after them: a packet that splats to one pixel and half is one
    atomic add a footprint pixel, a packet of two a loop over its lanes (cornell 640x480, a
    map of 2..8x around 32 samples: 1.26x plain's CPU a sample with the runs in place, 1.18x
    so)."""
    odd = _odd_count(first, per_lane)
    values = np.stack([xy, xy | np.uint32(1 << 31)], axis=1).ravel()
    runs = np.stack([per_lane - odd, odd], axis=1).ravel()
    whole = runs // PACKET * PACKET
    out = _aligned_empty(int(runs.sum()), np.uint32)
    split = int(whole.sum())
    out[:split] = np.repeat(values, whole)
    out[split:] = np.repeat(values, runs - whole)
    return out


def _weight_table(table: np.ndarray, counts: np.ndarray, density: float, box: Rectangle,
                  width: int) -> np.ndarray:
    """Each sample's splat weight by the pixel and half it is splatted to (`_half_weights` of
    the pixel's count): float32 (2, box height, box width) flattened, the even half's weights
    then the odd half's."""
    n = counts.astype(np.float64)
    even = np.where(n >= 2, density / (2 * np.ceil(n / 2)), density)
    odd = np.where(n >= 2, density / (2 * np.maximum(n // 2, 1)), 0.0)
    local = (table // width - box.y) * box.width + (table % width - box.x)
    weights = np.zeros(2 * box.size, dtype=np.float32)
    weights[local] = even
    weights[box.size + local] = odd
    return weights


def _aligned_empty(size: int, dtype) -> np.ndarray:
    """An uninitialised 64-byte aligned array (see `_aligned`)."""
    itemsize = np.dtype(dtype).itemsize
    buffer = np.empty(size * itemsize + 64, dtype=np.uint8)
    offset = -buffer.ctypes.data % 64
    return buffer[offset:offset + size * itemsize].view(dtype)


def _aligned(array: np.ndarray, dtype=None) -> np.ndarray:
    """`array` in 64-byte aligned memory. drjit reads a numpy array in place, and a per-lane
    input's load is compiled with the buffer's alignment: numpy's own (16 bytes, sometimes 64)
    made the same launch compile one of two kernels at random."""
    array = np.ascontiguousarray(array, dtype=dtype or array.dtype)
    out = _aligned_empty(array.size, array.dtype)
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


def _prev_float(value):
    """The largest float32 below `value` (> 0): a sample's position stays in its pixel."""
    import drjit as dr
    import mitsuba as mi

    return dr.reinterpret_array(mi.Point2f, dr.reinterpret_array(mi.Point2u, value) - 1)


class _Kernel:
    """The launches of one render into one block, read back once (`sums`). Two kernels per
    (scene, max_depth, rr_depth): a uniform launch's lanes find their pixel and half by
    arithmetic, a sample map's read them from one uint32 a lane. Pixels, counts and weights are
    data, so any rectangle, samples per pixel or map reuses the two."""

    def __init__(self, scene, integrator, box: Rectangle, weights: np.ndarray | None, *,
                 total_spp: int) -> None:
        import mitsuba as mi

        self.scene, self.integrator, self.box = scene, integrator, box
        self.total_spp = total_spp
        self.gap = _half_gap(scene.filter_radius)
        self.weights = mi.Float(_aligned(weights)) if weights is not None else None
        # The odd half is splatted into a second copy of the image below the first (a gap of
        # rows wider than the filter between them), so every sample is one 4-channel splat: an
        # 8-channel block (all samples, then the odd ones again) cost 15-19% more CPU a sample
        # than plain Mitsuba's film.
        self.block = mi.ImageBlock(size=mi.ScalarVector2u(scene.width, 2 * scene.height + self.gap),
                                   offset=mi.ScalarPoint2i(0, 0), channel_count=4,
                                   rfilter=scene.sensor.film().rfilter(), border=False)
        self.dropped = 0

    def launch(self, launch: _Uniform | _Mapped, seed: int) -> None:
        import drjit as dr
        import mitsuba as mi

        sensor = self.scene.sensor
        height = self.scene.height
        sampler = sensor.sampler().fork()
        sampler.set_sample_count(launch.per if isinstance(launch, _Uniform)
                                 else launch.sampler_count)
        sampler.seed(dr.opaque(mi.UInt32, seed), launch.lanes)
        if isinstance(launch, _Uniform):
            x, y, is_odd = self._uniform_lanes(launch)
        else:
            packed = mi.UInt32(launch.lane_pixels)      # a load a lane (not a gather)
            x, y, is_odd = packed & 0xFFFF, (packed >> 16) & 0x7FFF, packed >= (1 << 31)
        splat, rgb, good = self._sample(sampler, x, y, is_odd)
        odd_rows = splat.y >= dr.opaque(mi.Float, height + self.gap)
        if isinstance(launch, _Uniform):
            k = dr.select(odd_rows, dr.opaque(mi.Float, launch.odd),
                          dr.opaque(mi.Float, launch.even))
        else:
            # The weight of the sample's pixel and half, read back from where it is splatted
            # (kept in its pixel: see `_sample`), so nothing but the position is carried
            # across the path (a weight gathered before it, or a slot kept for one after it,
            # cost about 3% of a pass: every value live across the integrator's loop is
            # saved around its calls).
            box = self.box
            fx, fy = mi.UInt32(splat.x), mi.UInt32(splat.y)
            at = (fy * dr.opaque(mi.UInt32, box.width) + fx
                  - dr.opaque(mi.UInt32, box.y * box.width + box.x)
                  - dr.select(odd_rows, dr.opaque(mi.UInt32, (height + self.gap - box.height)
                                                  * box.width), 0))
            k = dr.gather(mi.Float, self.weights, at)
        rgb = rgb * k
        self.block.put(splat, [rgb.x, rgb.y, rgb.z, k])
        # Counted by an atomic add of the rare bad lanes (dr.count kept a byte a lane).
        bad = dr.zeros(mi.UInt32, 2)
        dr.scatter_reduce(dr.ReduceOp.Add, bad, 1, dr.zeros(mi.UInt32, launch.lanes), ~good)
        dr.eval(self.block.tensor(), bad)
        self.dropped += int(bad[0])

    def _uniform_lanes(self, launch: _Uniform):
        """(x, y, is_odd) of each lane of a uniform launch: lane // per is its pixel, in
        float64 (exact: for lanes < 2^31 and per <= 2^20 the quotient's fraction stays 0.5 /
        per away from an integer; drjit has no vector integer division by an opaque value);
        a pixel's even-half lanes come first, its odd-half lanes after them (the same counts
        as by parity), so neighbouring lanes splat into the same half."""
        import drjit as dr
        import mitsuba as mi

        def quotient(value, divisor: int):
            inverse = dr.opaque(mi.Float64, 1.0 / divisor)
            return mi.UInt32(dr.floor((mi.Float64(value) + 0.5) * inverse))

        rect, per = launch.rect, launch.per
        lane = dr.arange(mi.UInt32, launch.lanes)
        slot = quotient(lane, per)
        sample = lane - slot * dr.opaque(mi.UInt32, per)
        is_odd = sample >= dr.opaque(mi.UInt32, per - _odd_count(launch.first, per))
        pixel = slot + dr.opaque(mi.UInt32, launch.start)
        row = quotient(pixel, rect.width)
        column = pixel - row * dr.opaque(mi.UInt32, rect.width)
        return (column + dr.opaque(mi.UInt32, rect.x), row + dr.opaque(mi.UInt32, rect.y),
                is_odd)

    def _sample(self, sampler, x, y, is_odd):
        """(splat position, RGB, finite) of one sample of pixel (x, y) a lane, through the
        scene's own integrator. The splat position is the pixel's, in the odd half's copy for
        an odd sample, kept inside that pixel (x + u rounds up to x + 1 for u near 1), so the
        pixel and half can be read back from it after the path."""
        import drjit as dr
        import mitsuba as mi

        scene, sensor = self.scene, self.scene.sensor
        width, height = scene.width, scene.height
        u = sampler.next_2d()
        position = mi.Point2f(mi.Float(x), mi.Float(y)) + u
        row = y + dr.select(is_odd, dr.opaque(mi.UInt32, height + self.gap), 0)
        corner = mi.Point2f(mi.Float(x), mi.Float(row))
        splat = dr.minimum(corner + u, _prev_float(corner + 1.0))
        aperture = sampler.next_2d() if sensor.needs_aperture_sample() else mi.Point2f(0.5)
        shutter = sensor.shutter_open()
        if sensor.shutter_open_time() > 0:
            shutter = shutter + sampler.next_1d() * sensor.shutter_open_time()
        wavelength = sampler.next_1d() if mi.is_spectral else mi.Float(0.5)
        uv = mi.Point2f(position.x / dr.opaque(mi.Float, width),
                        position.y / dr.opaque(mi.Float, height))
        ray, weight = sensor.sample_ray_differential(shutter, wavelength, uv, aperture)
        # As mi.render does: differentials shrink with the samples of the whole task.
        ray.scale_differential(dr.rsqrt(dr.opaque(mi.Float, max(1, self.total_spp))))
        radiance, _valid, _aovs = self.integrator.sample(scene.mi_scene, sampler, ray, None, True)
        rgb = mi.Color3f(weight * radiance) if mi.is_rgb else mi.srgb_to_xyz(weight * radiance)
        if mi.is_spectral:
            rgb = mi.xyz_to_srgb(mi.spectrum_to_srgb(weight * radiance, ray.wavelengths))
        good = dr.isfinite(rgb.x) & dr.isfinite(rgb.y) & dr.isfinite(rgb.z)
        return splat, dr.select(good, rgb, 0.0), good

    def sums(self, region: Rectangle) -> np.ndarray:
        """The render's sums over `region` (float32 (h, w, 8)). Only the region is read back
        (the block is the whole image, the same for every task, so its size and offset stay
        out of the kernel): a full-size copy cost 95 ms a pass at 640x480."""
        height, gap = self.scene.height, self.gap
        full = np.asarray(self.block.tensor()).reshape(2 * height + gap, self.scene.width, 4)
        even = full[:height][region.slices]
        odd = full[height + gap:][region.slices]
        data = np.empty((region.height, region.width, CHANNELS), dtype=np.float32)
        data[..., :4] = even
        data[..., :4] += odd
        data[..., 4:] = odd
        return data
