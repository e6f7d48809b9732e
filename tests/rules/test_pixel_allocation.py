"""Rules `samples`, per block: a task's shape sqrt(v_b / c_b) and its effective figures. Pure."""

import numpy as np
import pytest
from hypothesis import assume, given, settings, strategies as st
from hypothesis.extra.numpy import arrays

from magarro.rules.pixel_allocation import (
    MAX_SPREAD, MIN_SAMPLES, PACKET_MEAN, PACKET_SAMPLES, VARIANCE_FLOOR, block_counts,
    block_shape,
)

grids = st.tuples(st.integers(1, 4), st.integers(1, 4))


def _blocks(draw, shape):
    positive = st.floats(1e-3, 1e3, allow_nan=False)
    v = draw(arrays(np.float64, shape, elements=st.floats(0, 1e3, allow_nan=False)))
    c = draw(arrays(np.float64, shape, elements=positive))
    p = draw(arrays(np.float64, shape, elements=st.integers(1, 64).map(float)))
    return v, c, p


@st.composite
def tasks(draw):
    return _blocks(draw, draw(grids))


@settings(max_examples=30, deadline=None)
@given(tasks())
def test_block_shape__any_task__mean_one_bounded_and_figures_exact(task):
    # the shape's pixel-weighted mean is 1 and it stays within MAX_SPREAD of it; for any mean n
    # the task's error and cost under n * shape are V' / n and C' * n (per pixel)
    v, c, p = task
    s = block_shape(v, c, p)
    assert (p * s.shape).sum() / p.sum() == pytest.approx(1.0, rel=1e-9)
    assert s.shape.min() >= 1 / MAX_SPREAD * (1 - 1e-6) and s.shape.max() <= MAX_SPREAD * (1 + 1e-6)
    for n in (3.0, 250.0):
        error = (p * v / (n * s.shape)).sum() / p.sum()
        cost = (p * c * n * s.shape).sum() / p.sum()
        assert error == pytest.approx(s.variance / n, rel=1e-9, abs=1e-300)
        assert cost == pytest.approx(s.cost * n, rel=1e-9)


@settings(max_examples=30, deadline=None)
@given(tasks())
def test_block_shape__floor_and_bounds_not_reached__the_optimum_at_equal_cost(task):
    # where neither the floor nor the spread binds, error x cost (the figure at equal cost) is
    # the Lagrange optimum (sum p sqrt(v c) / P)^2, at most uniform sampling's
    v, c, p = task
    mean_v = (p * v).sum() / p.sum()
    raw = np.sqrt(v / c)
    raw = raw / ((p * raw).sum() / p.sum()) if raw.any() else raw
    assume(mean_v > 0 and (v >= VARIANCE_FLOOR * mean_v).all())
    assume(raw.min() > 1 / MAX_SPREAD and raw.max() < MAX_SPREAD)
    s = block_shape(v, c, p)
    optimum = ((p * np.sqrt(v * c)).sum() / p.sum()) ** 2
    assert s.variance * s.cost == pytest.approx(optimum, rel=1e-6)
    assert optimum <= mean_v * (p * c).sum() / p.sum() * (1 + 1e-9)


def test_block_shape__four_times_the_variance__twice_the_samples():
    # two blocks of equal pixels: v x4 -> n x2 (sqrt(v / c)); c x4 -> n / 2
    s = block_shape(np.array([[1.0, 4.0]]), np.array([[1.0, 1.0]]), np.array([[64.0, 64.0]]))
    assert s.shape[0, 1] == pytest.approx(2 * s.shape[0, 0])
    s = block_shape(np.array([[1.0, 1.0]]), np.array([[1.0, 4.0]]), np.array([[64.0, 64.0]]))
    assert s.shape[0, 0] == pytest.approx(2 * s.shape[0, 1])


def test_block_shape__a_block_the_pilot_saw_as_zero__floored_not_starved():
    # a pilot of a few samples missed a block's rare bright path (v = 0): it keeps
    # sqrt(VARIANCE_FLOOR) of the mean's samples, not none
    s = block_shape(np.array([[0.0, 1.0, 1.0, 1.0]]), np.ones((1, 4)), np.full((1, 4), 64.0))
    assert s.shape[0, 0] == pytest.approx(np.sqrt(VARIANCE_FLOOR * 0.75) * s.shape[0, 1], rel=1e-6)


def test_block_shape__one_block_all_the_variance__held_within_the_spread():
    s = block_shape(np.array([[1e6, 1e-9, 1e-9, 1e-9]]), np.ones((1, 4)), np.full((1, 4), 64.0))
    assert s.shape.max() / s.shape.min() <= MAX_SPREAD ** 2 * (1 + 1e-9)


def test_block_shape__no_variance_anywhere__uniform():
    s = block_shape(np.zeros((2, 3)), np.ones((2, 3)), np.full((2, 3), 64.0))
    assert np.allclose(s.shape, 1.0) and s.variance == 0.0


@pytest.mark.parametrize("v, c, p, message", [
    (np.ones((1, 2)), np.ones((1, 3)), np.ones((1, 2)), "one non-empty shape"),
    (np.array([[np.nan]]), np.ones((1, 1)), np.ones((1, 1)), "variance must be finite"),
    (np.ones((1, 1)), np.array([[-1.0]]), np.ones((1, 1)), "cost must be finite"),
    (np.ones((1, 1)), np.zeros((1, 1)), np.ones((1, 1)), "cost > 0"),
    (np.ones((1, 1)), np.ones((1, 1)), np.zeros((1, 1)), "no pixels"),
])
def test_block_shape__bad_blocks__clear_error(v, c, p, message):
    with pytest.raises(ValueError, match=message):
        block_shape(v, c, p)


def test_block_counts__mean_and_floor__rounded_never_below_two():
    shape = np.array([[0.1, 1.0], [1.9, 1.0]])
    assert block_counts(shape, 10).tolist() == [[MIN_SAMPLES, 10], [19, 10]]
    with pytest.raises(ValueError, match="mean samples"):
        block_counts(shape, 0)


@settings(max_examples=40, deadline=None)
@given(arrays(np.float64, st.tuples(st.integers(1, 12), st.integers(1, 12)),
              elements=st.floats(1 / MAX_SPREAD, MAX_SPREAD)),
       st.floats(PACKET_MEAN, 4096))
def test_block_counts__large_mean__whole_packets_total_kept(shape, mean):
    # from a mean of PACKET_MEAN every block gets whole packets (the kernel's cheap case), the
    # total stays the plan's within one packet a block, and no block strays 1.5 packets
    target = shape * mean
    counts = block_counts(shape, mean)
    assert counts.shape == shape.shape
    assert (counts % PACKET_SAMPLES == 0).all() and (counts >= PACKET_SAMPLES).all()
    floor_lift = np.maximum(PACKET_SAMPLES - target, 0).sum()
    assert -PACKET_SAMPLES <= counts.sum() - target.sum() <= PACKET_SAMPLES + 1.5 * floor_lift + 1e-6
    assert (np.abs(counts - target) <= 1.5 * PACKET_SAMPLES + 1e-6).all()


def test_block_counts__mean_of_250__spread_evenly_between_packets():
    # one block at 250 a pixel is 256; 16 of them alternate 224 and 256 around it (total kept)
    assert block_counts(np.array([1.0]), 250).tolist() == [256]
    counts = block_counts(np.ones((4, 4)), 250)
    assert set(counts.ravel().tolist()) == {224, 256} and abs(counts.sum() - 16 * 250) <= 32


def test_block_counts__packet_one__each_block_rounded_alone():
    shape = np.array([[0.5, 1.5]])
    assert block_counts(shape, 101, packet=1).tolist() == [[50, 152]]
    with pytest.raises(ValueError, match="packet"):
        block_counts(shape, 101, packet=0)


def test_block_shape__cost_weight__shape_leans_on_cost_less_figures_keep_all_of_it():
    # two blocks of equal variance, the second 4x dearer: weight 1 gives it half the samples
    # (sqrt(1/4)), weight 0 the same as the first; C' is the cost of each shape as it is
    v, c, p = np.array([1.0, 1.0]), np.array([1.0, 4.0]), np.array([64.0, 64.0])
    full = block_shape(v, c, p)
    blind = block_shape(v, c, p, cost_weight=0.0)
    half = block_shape(v, c, p, cost_weight=0.5)
    assert full.shape[1] / full.shape[0] == pytest.approx(0.5)
    assert blind.shape.tolist() == pytest.approx([1.0, 1.0]) and blind.cost == pytest.approx(2.5)
    assert full.shape[1] / full.shape[0] < half.shape[1] / half.shape[0] < 1.0
    assert full.cost == pytest.approx((64 * full.shape * c).sum() / 128)
    with pytest.raises(ValueError, match="cost weight"):
        block_shape(v, c, p, cost_weight=1.5)
