"""Composition of tiles into one image, with linear weights across each interpolation band.

Each tile's weight is a product of 1-D ramps that fall linearly from 1 to 0 across a band of
2 x `band` pixels centred on each of its task's inner edges (none at the image border); where
tiles overlap, weights are normalised, so two neighbours with one band sum to 1 and neighbours
rendered with different samples fade into each other instead of meeting at a seam. Every pixel
of a task's own rectangle keeps a weight above 1/4 from its own tile, so the normalisation never
divides by zero. Tiles with NaN or Inf are rejected and reported, never blended in.

`compose` takes (tile, pixels) pairs where a tile is anything with a `task_id` and a `spec` (the
ontology's `tile-spec`: rectangle, band, image size, seed): the render core's `RenderedTile` and
an agent's `tile-result` both are, so neither is rebuilt into the other.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, Sequence

import numpy as np

from magarro.ontology.rectangle import Rectangle
from magarro.render.finite import nonfinite_pixels

if TYPE_CHECKING:
    from magarro.ontology.rendering import TileSpec


class Banded(Protocol):
    """What composition reads of a tile besides its pixels."""

    @property
    def task_id(self) -> int | str: ...

    @property
    def spec(self) -> TileSpec: ...


@dataclass(frozen=True)
class RejectedTile:
    task_id: int | str
    reason: str


@dataclass(frozen=True, eq=False)
class Composition:
    """The composed linear image; pixels no accepted tile covers are 0 and counted."""

    image: np.ndarray
    rejected: tuple[RejectedTile, ...]
    uncovered_pixels: int

    @property
    def complete(self) -> bool:
        return not self.rejected and self.uncovered_pixels == 0


def compose(tiles: Sequence[tuple[Banded, np.ndarray]], width: int, height: int) -> Composition:
    """Blend `tiles`, (tile, its pixels over `spec.tile`) pairs whose task rectangles cover the
    image exactly once, into one image."""
    _check_cover([t.spec.rect for t, _ in tiles], width, height)
    total = np.zeros((height, width, 3), dtype=np.float64)
    weights = np.zeros((height, width), dtype=np.float64)
    rejected = []
    for tile, pixels in tiles:
        problem = _problem(tile.spec, pixels, width, height)
        if problem:
            rejected.append(RejectedTile(tile.task_id, problem))
            continue
        spec = tile.spec
        grown = spec.tile
        w = band_weights(spec.rect, grown, spec.band, width, height)
        total[grown.slices] += w[..., None] * pixels
        weights[grown.slices] += w
    covered = weights > 0
    image = np.zeros((height, width, 3), dtype=np.float32)
    image[covered] = (total[covered] / weights[covered][:, None]).astype(np.float32)
    return Composition(image=image, rejected=tuple(rejected), uncovered_pixels=int((~covered).sum()))


def band_weights(rect: Rectangle, grown: Rectangle, band: int, width: int, height: int) -> np.ndarray:
    """The tile's weight over its grown rectangle (grown.height, grown.width)."""
    wx = _ramp(rect.x, rect.x1, grown.x, grown.x1, band, width)
    wy = _ramp(rect.y, rect.y1, grown.y, grown.y1, band, height)
    return np.outer(wy, wx)


def _ramp(start: int, end: int, g0: int, g1: int, band: int, size: int) -> np.ndarray:
    centres = np.arange(g0, g1) + 0.5
    if band == 0:
        return ((centres > start) & (centres < end)).astype(np.float64)
    ramp = np.ones_like(centres)
    if start > 0:
        ramp *= np.clip((centres - (start - band)) / (2 * band), 0.0, 1.0)
    if end < size:
        ramp *= np.clip(((end + band) - centres) / (2 * band), 0.0, 1.0)
    return ramp


def _problem(spec: TileSpec, pixels: np.ndarray, width: int, height: int) -> str:
    if (spec.image_width, spec.image_height) != (width, height):
        return f"rendered for a {spec.image_width}x{spec.image_height} image, not {width}x{height}"
    grown = spec.tile
    if pixels.shape != (grown.height, grown.width, 3):
        return f"pixels of shape {pixels.shape} for a {grown.width}x{grown.height} tile"
    bad = nonfinite_pixels(pixels)
    if bad:
        return f"{bad} pixels with NaN or Inf (task {spec.rect.describe()}, seed {spec.seed})"
    return ""


def _check_cover(rects: Sequence[Rectangle], width: int, height: int) -> None:
    count = np.zeros((height, width), dtype=np.int32)
    for r in rects:
        if not r.fits(width, height):
            raise ValueError(f"task {r} lies outside the {width}x{height} image")
        count[r.slices] += 1
    if (count != 1).any():
        holes, doubles = int((count == 0).sum()), int((count > 1).sum())
        raise ValueError(f"tasks must cover the image exactly once: {holes} pixels uncovered, {doubles} covered twice")
