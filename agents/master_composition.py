"""The Master's composition step (workflow step 7): sample sums from the Repository into one image.

Every task ships the exact sample sums of its pixels (render/sample_sums.py), fetched and checked
as soon as its result arrives (`fetch_sums`): sums that cannot be fetched, have the wrong shape or
hold NaN/Inf are a failed task and are rendered again, so composition only adds good sums.

- Rules `samples` (every task unbiased, no band): the pilots' sums and every pass's sums are
  added into one full-image accumulator and divided once: exact, seamless, no band, no margin.
  Each pass is scaled by one number first (`pass_scales`), so that the weight per unit area is
  the same everywhere, whatever the tasks' samples, sample maps and number of passes.
- Rules `paper` (tasks rendered with different depths and samples: biased, and unequal): each
  task's sums are resolved over its rectangle grown by its band and blended across the bands
  (`magarro.render.interpolation_band`), as in the paper; the pilots are left out (the tasks are
  other estimators than the pilot's), and the report says so.

The image goes back to the Repository as EXR (linear) and PNG (sRGB), encoded in memory side by
side and uploaded as each is ready (`ship_image`).
"""

from __future__ import annotations

import asyncio
import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from magarro.agents.blob_store import BlobClient, BlobError
from magarro.ontology.rendering import Analysis, BlobRef, TileResult
from magarro.ontology.rectangle import Rectangle


@dataclass(frozen=True, eq=False)
class Composed:
    """What the report needs of the composition (besides the image blobs)."""

    image: np.ndarray
    mode: str                       # "sums" or "bands"
    uncovered_pixels: int
    rejected: tuple = ()
    band_seconds: float = 0.0       # what blending across bands cost (mode "bands")
    estimated_error: float | None = None
    sums: np.ndarray | None = None  # the image's sums, when its error is left to estimate


async def fetch_sums(blobs: BlobClient, ref: BlobRef, region: Rectangle,
                     what: str) -> tuple[np.ndarray | None, str]:
    """The sums of `region` and "", or None and what is wrong with them."""
    from magarro.render.finite import nonfinite_pixels
    from magarro.render.sample_sums import sums_from_npy

    try:
        data = await blobs.fetch(ref)
        sums = await asyncio.to_thread(sums_from_npy, data, shape=(region.height, region.width))
    except (BlobError, ValueError) as error:
        return None, f"{what} unusable: {error}"
    bad = nonfinite_pixels(sums)
    if bad:
        return None, f"{what} has {bad} NaN/Inf pixels"
    return sums, ""


async def fetch_tile(blobs: BlobClient, tile: TileResult) -> tuple[np.ndarray | None, str]:
    """The task's sums and "", or None and what is wrong with them."""
    spec = tile.spec
    grown = spec.tile
    region = tile.sums_region
    if not (region.holds(grown) and region.fits(spec.image_width, spec.image_height)):
        return None, f"tile {tile.task_id}: its region does not hold its rectangle"
    return await fetch_sums(blobs, tile.tile, region, f"tile {tile.task_id}")


def _band_pixels(tile: TileResult, sums: np.ndarray) -> np.ndarray:
    """The task's image over `spec.tile` (its rectangle grown by its band), resolved from its
    sums over `sums_region`."""
    from magarro.render.sample_sums import resolve

    region, grown = tile.sums_region, tile.spec.tile
    top, left = grown.y - region.y, grown.x - region.x
    return np.ascontiguousarray(resolve(sums)[top:top + grown.height, left:left + grown.width])


@dataclass(frozen=True)
class PassFigures:
    """What the combination needs of one rendered pass: its task and the task's pixels, its
    splat weight per unit area (`sample_weight` x `spp` of its spec: render/pixel_kernel) and
    the samples it rendered."""

    task_id: str
    pixels: int
    density: float
    samples: float


def pass_scales(passes: list[PassFigures], *, pilot_spp: float = 0.0,
                pilot_tasks: frozenset | set = frozenset()) -> list[float]:
    """One scalar per pass, so that the weight per unit area is the same everywhere. Pure.

    The pilot (weight 1 a sample) has density `pilot_spp` over the tasks in `pilot_tasks`, 0
    elsewhere (a pilot left out). The total is G = pilot_spp + S, S the tasks' samples per
    pixel over all their pixels, so a task's sample weighs on average what a pilot's does.
    A task's passes share G less the pilot's density over it in proportion to their samples:
    with one sample map, every sample of a pixel then weighs the same in every pass.

    One number per pass is enough: each pass has a uniform density over its task's pixels
    whatever its sample map (each sample of a pixel of n weighs density / n), scaling passes
    keeps every density uniform, and a constant total density is the film's own filter."""
    samples: dict[str, float] = {}
    pixels: dict[str, int] = {}
    for p in passes:
        if not (np.isfinite(p.density) and p.density > 0 and np.isfinite(p.samples)
                and p.samples > 0 and p.pixels > 0):
            raise ValueError(f"pass of task {p.task_id}: pixels {p.pixels}, density "
                             f"{p.density} and samples {p.samples} must be finite and > 0")
        if pixels.setdefault(p.task_id, p.pixels) != p.pixels:
            raise ValueError(f"passes of task {p.task_id} cover {pixels[p.task_id]} and "
                             f"{p.pixels} pixels")
        samples[p.task_id] = samples.get(p.task_id, 0.0) + p.samples
    if not passes:
        return []
    total = pilot_spp + sum(samples.values()) / sum(pixels.values())
    return [(total - (pilot_spp if p.task_id in pilot_tasks else 0.0))
            * p.samples / samples[p.task_id] / p.density for p in passes]


def compose_sums(tiles: list[tuple[TileResult, np.ndarray]], width: int, height: int, *,
                 pilot=None, pilot_spp: int = 0, estimate: bool = True) -> Composed:
    """Pure: the image of the tasks' sums (plus `pilot`, a SumsAccumulator of `pilot_spp`
    samples a pixel, when given), and its error estimated from its own two halves (rules
    samples; none across bands; with `estimate` False, left to the caller: `sums` holds the
    image's sums for `estimated_error`). `tiles` may hold any number of passes of a task: each pass
    that says its density is scaled by one number (`pass_scales`) so that the weight per unit
    area is the same everywhere; one that does not (a splatting integrator's share of the
    whole image, an old agent's) is added as it is."""
    from magarro.render.interpolation_band import compose
    from magarro.render.sample_sums import SumsAccumulator

    if any(t.spec.band > 0 for t, _ in tiles):
        started = time.perf_counter()
        composition = compose([(t, _band_pixels(t, s)) for t, s in tiles], width, height)
        return Composed(image=composition.image, mode="bands",
                        uncovered_pixels=composition.uncovered_pixels,
                        rejected=composition.rejected, band_seconds=time.perf_counter() - started)
    total = SumsAccumulator(width, height)
    if pilot is not None:
        total.data += pilot.data
    scales = _scales(tiles, pilot, pilot_spp)
    for (tile, sums), scale in zip(tiles, scales):
        total.add(tile.sums_region, sums if scale == 1.0 else sums * np.float32(scale))
    return Composed(image=total.image(), mode="sums", uncovered_pixels=int(total.uncovered.sum()),
                    estimated_error=estimated_error(total.data) if estimate else None,
                    sums=None if estimate else total.data)


def estimated_error(sums: np.ndarray) -> float | None:
    """The image's relMSE estimated from its two halves (render/sample_sums), None if none."""
    from magarro.render.sample_sums import estimated_relmse

    error = estimated_relmse(sums)
    return error if np.isfinite(error) else None


def _scales(tiles, pilot, pilot_spp: int) -> list[float]:
    """Each tile's scale: `pass_scales` over the tiles that say their density, 1 for others.
    The pilot counts over a task whose rectangle it covers (its weight over most of it: a
    pilot an agent failed to deliver is not there)."""
    from magarro.render.sample_sums import W

    weighed = [i for i, (t, _) in enumerate(tiles) if t.density is not None and t.samples > 0]
    if not weighed:
        return [1.0] * len(tiles)
    covered = set()
    if pilot is not None and pilot_spp > 0:
        for i in weighed:
            t = tiles[i][0]
            r = t.spec.rect
            inside = pilot.data[r.y:r.y + r.height, r.x:r.x + r.width, W]
            if (inside > 0).mean() > 0.5:
                covered.add(t.task_id)
    found = pass_scales([PassFigures(task_id=tiles[i][0].task_id, pixels=tiles[i][0].spec.rect.size,
                                     density=tiles[i][0].density,
                                     samples=float(tiles[i][0].samples)) for i in weighed],
                        pilot_spp=pilot_spp if covered else 0.0, pilot_tasks=covered)
    scales = [1.0] * len(tiles)
    for i, k in zip(weighed, found):
        scales[i] = k
    return scales


def encode_exr(image: np.ndarray) -> bytes:
    """Linear float32 EXR bytes, ZIP-compressed (lossless), encoded in memory by OpenEXR's own
    bindings: at 640x480 30 ms and 1.4 MB where Mitsuba's Bitmap (PIZ, its only lossless
    choice) took 0.13-0.85 s for 2.5 MB, and no drjit thread count to raise around it."""
    import io

    import OpenEXR

    from magarro.render.image_io import check_image

    check_image(image, "the image")
    pixels = np.ascontiguousarray(image[..., :3], dtype=np.float32)
    out = io.BytesIO()
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                 {"RGB": pixels}).write(out)
    return out.getvalue()


def encode_png(image: np.ndarray) -> bytes:
    """sRGB PNG bytes, encoded in memory."""
    import io

    from PIL import Image

    from magarro.render.image_io import check_image, to_srgb8

    check_image(image, "the image")
    out = io.BytesIO()
    # zlib level 1: 23 against 41 CPU ms at 640x480 for 8% more bytes (a noisy image), so the
    # PNG is ready when the EXR beside it is (32 ms): the end of a work is all agents' idle time
    Image.fromarray(to_srgb8(image[..., :3])).save(out, format="PNG", compress_level=1)
    return out.getvalue()


async def ship_image(blobs: BlobClient, repository_url: str,
                     image: np.ndarray) -> tuple[BlobRef, BlobRef]:
    """EXR and PNG encoded side by side (each in a thread: the agents are idle now) and each
    uploaded as soon as it is encoded."""
    async def one(encode) -> BlobRef:
        return await blobs.upload(repository_url, await asyncio.to_thread(encode, image))

    exr, png = await asyncio.gather(one(encode_exr), one(encode_png))
    return exr, png


def rebased(ref: BlobRef, repository_url: str) -> BlobRef:
    """`ref` served by the Repository at `repository_url`: blobs are named by digest, so a tile
    stored by an earlier run (whose server had another port) is fetched from today's."""
    return BlobRef(url=f"{repository_url.rstrip('/')}/blobs/{ref.sha256}", sha256=ref.sha256,
                   size=ref.size)


async def compose_work(blobs: BlobClient, repository_url: str, analysis: Analysis, progress,
                       sums: dict, *, pilot=None, pilot_spp: int = 0,
                       passes: list[tuple[TileResult, np.ndarray]] = ()) -> tuple[BlobRef, BlobRef, Composed]:
    """Add (or blend) every done task's sums (each pass of a task is a row of `progress.done`);
    upload EXR and PNG. Sums reused from an earlier run are fetched (and checked) here."""
    import msgspec

    tiles = []
    for row, finished in sorted(progress.done.items()):
        tile = finished.result
        data = sums.get(row)
        if data is None:
            moved = msgspec.structs.replace(tile, tile=rebased(tile.tile, repository_url))
            data, problem = await fetch_tile(blobs, moved)
            if problem:
                raise ValueError(f"reused {problem}")
        tiles.append((tile, data))
    tiles.extend(passes)     # further passes of tasks (top-up passes), already fetched
    composed = await asyncio.to_thread(
        compose_sums, tiles, analysis.image_width, analysis.image_height, pilot=pilot,
        pilot_spp=pilot_spp, estimate=False)
    if composed.sums is None:
        exr_ref, png_ref = await ship_image(blobs, repository_url, composed.image)
        return exr_ref, png_ref, composed
    # The error estimate (47 CPU ms at 640x480) is for the report: beside the encoding and
    # uploads, not before them (the end of a work is all agents' idle time).
    (exr_ref, png_ref), error = await asyncio.gather(
        ship_image(blobs, repository_url, composed.image),
        asyncio.to_thread(estimated_error, composed.sums))
    return exr_ref, png_ref, dataclasses.replace(composed, estimated_error=error, sums=None)


# -- the preview of a running work (the dashboard's partially composed image) -------------------

PREVIEW_INTERVAL_S = 1.0   # at most one preview a second: a PNG encode and an upload each
PREVIEW_MAX_SIDE = 512     # pixels: the dashboard shows it small; a 4K frame would cost seconds


def preview_png(analysis: Analysis, done: dict, sums: dict) -> bytes:
    """A PNG of the tasks finished so far (`done`: task id -> `Finished`, and `sums`: task id
    -> its checked sample sums, copies, since this runs in a thread while tiles arrive): each
    done task's own rectangle resolved from its sums into a black image, without the pilots or
    the band blending of the final composition, scaled down to `PREVIEW_MAX_SIDE`. Tasks reused
    from an earlier run and not fetched yet stay black. Pure and blocking: run it in a thread."""
    import io

    from PIL import Image

    from magarro.render.image_io import to_srgb8
    from magarro.render.sample_sums import resolve

    width, height = analysis.image_width, analysis.image_height
    image = np.zeros((height, width, 3), dtype=np.float32)
    for task_id, finished in done.items():
        data = sums.get(task_id)
        if data is None:
            continue
        r, g = finished.result.spec.rect, finished.result.sums_region
        image[r.y:r.y + r.height, r.x:r.x + r.width] = \
            resolve(data[r.y - g.y:r.y - g.y + r.height, r.x - g.x:r.x - g.x + r.width])
    step = max(1, -(-max(width, height) // PREVIEW_MAX_SIDE))
    out = io.BytesIO()
    Image.fromarray(to_srgb8(image[::step, ::step])).save(out, format="PNG")
    return out.getvalue()


class PreviewClock:
    """When the next preview is due: after a tile arrives, at most every `interval` seconds."""

    def __init__(self, interval: float = PREVIEW_INTERVAL_S) -> None:
        self.interval = interval
        self.last = -float("inf")
        self.pending = False   # a tile arrived that no preview shows yet

    def tile_arrived(self) -> None:
        self.pending = True

    def due(self, now: float) -> bool:
        if self.pending and now - self.last >= self.interval:
            self.pending, self.last = False, now
            return True
        return False
