"""Composition with interpolation bands over synthetic tiles (pure)."""

import numpy as np
import pytest

from magarro.render.interpolation_band import band_weights, compose
from magarro.ontology.rectangle import Rectangle
from magarro.ontology.rendering import TileSpec
from magarro.render.tile import pixels_from_npy, pixels_to_npy

SHA = "d" * 64


def _tile(task_id, rect, band, image, w, h, *, spp=4):
    """(the tile, its pixels): a tile-spec as an agent's tile-result carries it."""
    spec = TileSpec(scene_sha256=SHA, image_width=w, image_height=h, rect=rect, band=band,
                    spp=spp, max_depth=4, seed=0, variant="llvm_ad_rgb")
    return _Tile(task_id, spec), image[spec.tile.slices].astype(np.float32)


class _Tile:
    """Any object with a task id and a spec is a tile to compose."""

    def __init__(self, task_id, spec):
        self.task_id, self.spec = task_id, spec


def _grid(w, h, n):
    xs = np.linspace(0, w, n + 1).astype(int)
    return [Rectangle(int(a), 0, int(b - a), h) for a, b in zip(xs, xs[1:]) if b > a]


@pytest.mark.parametrize("band", [0, 1, 3, 40])
def test_compose__constant_tiles__constant_image_for_any_band(band):
    image = np.full((10, 30, 3), 0.25)
    tiles = [_tile(i, r, band, image, 30, 10) for i, r in enumerate(_grid(30, 10, 5))]
    out = compose(tiles, 30, 10)
    assert out.complete and np.allclose(out.image, 0.25)


def test_band_weights__two_neighbours_same_band__sum_to_one():
    w, h, band = 20, 4, 3
    a, b = Rectangle(0, 0, 10, h), Rectangle(10, 0, 10, h)
    total = np.zeros((h, w))
    for r in (a, b):
        g = r.grown(band, w, h)
        total[g.slices] += band_weights(r, g, band, w, h)
    assert np.allclose(total, 1.0)


def test_compose__band_blends_offset_tiles_linearly():
    # left tile renders 0, right tile renders 1, band 4 -> a ramp instead of a step
    w, h, band = 24, 2, 4
    left, right = Rectangle(0, 0, 12, h), Rectangle(12, 0, 12, h)
    tiles = [_tile(0, left, band, np.zeros((h, w, 3)), w, h), _tile(1, right, band, np.ones((h, w, 3)), w, h)]
    row = compose(tiles, w, h).image[0, :, 0]
    assert np.all(np.diff(row) >= 0) and np.max(np.diff(row)) <= 1 / (2 * band) + 1e-6


def test_compose__tile_with_nan__rejected_and_never_in_output():
    image = np.ones((8, 16, 3))
    bad = image.copy()
    bad[2, 12, 1] = np.nan
    rects = _grid(16, 8, 2)
    tiles = [_tile(0, rects[0], 1, image, 16, 8), _tile(1, rects[1], 1, bad, 16, 8)]
    out = compose(tiles, 16, 8)
    assert np.all(np.isfinite(out.image))
    assert [r.task_id for r in out.rejected] == [1] and "NaN" in out.rejected[0].reason
    assert out.uncovered_pixels > 0 and not out.complete


def test_compose__tasks_overlap_or_leave_holes__clear_error():
    image = np.ones((4, 8, 3))
    with pytest.raises(ValueError, match="exactly once"):
        compose([_tile(0, Rectangle(0, 0, 5, 4), 0, image, 8, 4)], 8, 4)


def test_npy__round_trip__same_pixels_and_no_pickle():
    pixels = np.random.default_rng(0).random((3, 5, 3)).astype(np.float32)
    assert np.array_equal(pixels_from_npy(pixels_to_npy(pixels), shape=(3, 5, 3)), pixels)
    with pytest.raises(ValueError):
        pixels_from_npy(b"not numpy")
    with pytest.raises(ValueError):
        pixels_from_npy(pixels_to_npy(pixels), shape=(5, 3, 3))
