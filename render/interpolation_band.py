"""Composition of tiles into one image, with linear weights across each interpolation band.

Each tile's weight is a product of 1-D ramps that fall linearly from 1 to 0 across a band of
2 x `band` pixels centred on each of its task's inner edges (none at the image border); where
tiles overlap, weights are normalised, so two neighbours with one band sum to 1 and neighbours
rendered with different samples fade into each other instead of meeting at a seam. Every pixel
of a task's own rectangle keeps a weight above 1/4 from its own tile, so the normalisation never
divides by zero. Tiles with NaN or Inf are rejected and reported, never blended in.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from magarro.render.rect import Rectangle
from magarro.render.tile import TileResult


@dataclass(frozen=True)
class RejectedTile:
    task_id: int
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


def compose(tiles: Sequence[TileResult], width: int, height: int) -> Composition:
    """Blend `tiles` (task rectangles must cover the image exactly once) into one image."""
    _check_cover([t.rect for t in tiles], width, height)
    total = np.zeros((height, width, 3), dtype=np.float64)
    weights = np.zeros((height, width), dtype=np.float64)
    rejected = []
    for tile in tiles:
        problem = _problem(tile, width, height)
        if problem:
            rejected.append(RejectedTile(tile.task_id, problem))
            continue
        w = band_weights(tile.rect, tile.grown, tile.settings.band, width, height)
        total[tile.grown.slices] += w[..., None] * tile.pixels
        weights[tile.grown.slices] += w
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


def _problem(tile: TileResult, width: int, height: int) -> str:
    if (tile.width, tile.height) != (width, height):
        return f"rendered for a {tile.width}x{tile.height} image, not {width}x{height}"
    if tile.grown != tile.rect.grown(tile.settings.band, width, height):
        return f"grown rectangle {tile.grown} does not match task {tile.rect} with band {tile.settings.band}"
    if tile.pixels.shape != (tile.grown.height, tile.grown.width, 3):
        return f"pixels of shape {tile.pixels.shape} for a {tile.grown.width}x{tile.grown.height} tile"
    bad = tile.nonfinite
    if bad:
        return f"{bad} pixels with NaN or Inf (task {tile.rect}, seed {tile.settings.seed})"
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
