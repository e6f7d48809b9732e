"""bench/sample_costs.allocation_gain: the bound on what a sample allocation can win."""

import numpy as np
import pytest

from sample_costs import allocation_gain


def test_allocation_gain__uniform_variance_and_cost__nothing_to_win():
    v = np.full((16, 24), 0.3)
    assert allocation_gain(v, np.ones_like(v), 4) == pytest.approx(1.0)


def test_allocation_gain__per_pixel_blocks__the_square_root_bound():
    rng = np.random.default_rng(1)
    v = rng.uniform(0.5, 2.0, size=(8, 8))        # within the spread: no clipping
    expected = np.sqrt(v).mean() ** 2 / v.mean()   # (E sqrt v)^2 / E v, flat cost
    assert allocation_gain(v, np.ones_like(v), 1) == pytest.approx(expected)
    assert expected < 1.0


def test_allocation_gain__cost_following_variance__gains_less_than_flat_cost():
    rng = np.random.default_rng(2)
    v = rng.uniform(0.2, 4.0, size=(32, 32))
    assert allocation_gain(v, v, 1) == pytest.approx(1.0)        # v / c flat: uniform is best
    assert allocation_gain(v, np.ones_like(v), 1) < allocation_gain(v, np.sqrt(v), 1) < 1.0


def test_allocation_gain__coarse_blocks__win_no_more_than_fine_ones():
    rng = np.random.default_rng(3)
    v = rng.gamma(0.5, size=(48, 64)) + 1e-3
    c = np.ones_like(v)
    assert allocation_gain(v, c, 1) <= allocation_gain(v, c, 8) <= allocation_gain(v, c, 64) + 1e-12


@pytest.mark.parametrize("cost", [np.zeros((4, 4)), np.full((4, 4), np.nan), np.ones((4, 5))])
def test_allocation_gain__bad_cost__value_error(cost):
    with pytest.raises(ValueError):
        allocation_gain(np.ones((4, 4)), cost, 2)


def test_allocation_gain__plan_from_smoothed_variance__judged_on_the_pixels():
    rng = np.random.default_rng(4)
    v = rng.uniform(0.5, 2.0, size=(8, 8))
    flat = np.full_like(v, v.mean())               # a plan that knows nothing: uniform
    assert allocation_gain(v, np.ones_like(v), 1, plan_variance=flat) == pytest.approx(1.0)
    assert allocation_gain(v, np.ones_like(v), 1, plan_variance=v) < 1.0
