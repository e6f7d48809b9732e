"""The pixel kernel's launch layout (pure numpy): which lane renders which pixel and half, with
what weight, in how many launches."""

import numpy as np
import pytest

from magarro.ontology.rectangle import Rectangle
from magarro.render.pixel_kernel import (
    _half_weights, _lane_pixels, _map_launches, _odd_count, _weight_table, pixel_table,
)

ODD = np.uint32(1 << 31)


def test_lane_pixels__counts_and_first__even_runs_then_odd_runs_by_parity():
    # pixel (x=3, y=1) with 5 samples numbered from 0: 3 even (0, 2, 4), 2 odd; pixel (x=4,
    # y=1) with 4 samples numbered from 3 (3..6): odd ones 3 and 5, even 4 and 6
    xy = np.array([1 << 16 | 3, 1 << 16 | 4], dtype=np.uint32)
    lanes = _lane_pixels(xy, np.array([5, 4]), np.array([0, 3]))
    assert lanes.tolist() == [xy[0]] * 3 + [xy[0] | ODD] * 2 + [xy[1]] * 2 + [xy[1] | ODD] * 2
    assert lanes.ctypes.data % 64 == 0 and lanes.dtype == np.uint32


def test_lane_pixels__long_runs__whole_packets_first_then_the_rest():
    # runs of 20 and 36 lanes (even and odd halves of one pixel of 40 samples, of a second of
    # 32): 16 + 16 + 16 + 32 lanes in packets of one pixel and half, then the rest (4, 4, 4, 0)
    xy = np.array([7, 9], dtype=np.uint32)
    lanes = _lane_pixels(xy, np.array([40, 32]), np.array([0, 0])).tolist()
    pure = [7] * 16 + [7 | ODD] * 16 + [9] * 16 + [9 | ODD] * 16
    assert lanes == pure + [7] * 4 + [7 | ODD] * 4
    assert sorted(lanes) == sorted([7] * 20 + [7 | ODD] * 20 + [9] * 16 + [9 | ODD] * 16)


def test_odd_count__any_first__the_odd_numbers_in_the_range():
    for first in range(6):
        for count in range(7):
            expected = sum(1 for s in range(first, first + count) if s % 2)
            assert _odd_count(first, count) == expected


def test_map_launches__pixels_fit__whole_pixels_per_launch_at_most_lanes():
    # a pixel's samples stay in one launch (its runs of one half as long as they can be);
    # every sample is rendered once; no launch over the budget
    rect = Rectangle(2, 3, 6, 5)
    table = pixel_table([rect], 20)
    counts = np.arange(len(table)) % 7 + 2
    launches = _map_launches(table, counts, lanes=40, width=20)
    assert sum(launch.lanes for launch in launches) == counts.sum()
    assert all(launch.lanes <= 40 for launch in launches)
    for launch in launches:          # whole pixels, in table order (runs under a packet)
        pixels = [int(v) & 0x7FFFFFFF for v in launch.lane_pixels]
        xy = [(p >> 16) * 20 + (p & 0xFFFF) for p in pixels]
        assert xy == sorted(xy)
        n = np.bincount(np.searchsorted(table, xy), minlength=len(table))
        assert ((n == 0) | (n == counts)).all()


def test_map_launches__pixel_over_the_budget__split_nearly_equally_numbered_on():
    table = pixel_table([Rectangle(0, 0, 1, 1)], 4)
    launches = _map_launches(table, np.array([25]), lanes=10, width=4)
    assert [launch.lanes for launch in launches] == [9, 8, 8]
    odd = sum(int((launch.lane_pixels >= ODD).sum()) for launch in launches)
    assert odd == 12                                      # samples 0..24: 12 odd numbers


@pytest.mark.parametrize("n", [1, 2, 3, 8, 9])
def test_half_weights__n_samples__density_in_all_half_in_each(n):
    even, odd = _half_weights(n, 6.0)
    assert even * -(-n // 2) + odd * (n // 2) == pytest.approx(6.0)
    if n >= 2:
        assert even * -(-n // 2) == pytest.approx(3.0) and odd * (n // 2) == pytest.approx(3.0)


def test_weight_table__two_rects__each_pixel_its_half_weights_zero_elsewhere():
    rects = [Rectangle(1, 1, 2, 1), Rectangle(4, 2, 1, 2)]
    box = Rectangle(1, 1, 4, 3)
    table = pixel_table(rects, 10)
    counts = np.array([2, 3, 4, 5])
    weights = _weight_table(table, counts, 6.0, box, 10).reshape(2, 3, 4)
    for p, n in zip(table, counts):
        y, x = divmod(int(p), 10)
        assert (weights[0, y - 1, x - 1], weights[1, y - 1, x - 1]) == pytest.approx(
            _half_weights(int(n), 6.0))
    assert np.count_nonzero(weights) == 8


def test_prev_float__integer_corner__below_it_and_in_the_pixel_before():
    # x + u rounds up to x + 1 for u near 1 (970 + (1 - 2^-24) == 971.0 in float32): the
    # splat is kept below the next pixel, so its pixel and half can be read back from it
    import mitsuba as mi

    from magarro.render.pixel_kernel import _prev_float
    from magarro.render.variant import select_variant

    if select_variant().startswith("scalar"):
        pytest.skip("the pixel kernel needs a vectorised variant")
    corner = mi.Point2f(mi.Float([301.0, 1.0, 0.0]), mi.Float([970.0, 2.0, 65000.0]))
    rounded = corner + mi.Point2f(1.0 - 2.0 ** -24)
    assert np.asarray(rounded.y)[0] == 971.0
    below = _prev_float(corner + 1.0)
    for axis, top in ((below.x, corner.x), (below.y, corner.y)):
        values, tops = np.asarray(axis), np.asarray(top)
        assert (values < tops + 1).all() and (np.floor(values) == tops).all()
