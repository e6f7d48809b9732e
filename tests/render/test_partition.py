"""Three-level partitioning over synthetic importance maps (pure, milliseconds)."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from magarro.render.importance import map_from_cost, uniform_map
from magarro.render.partition import partition


def _covers_once(p):
    count = np.zeros((p.height, p.width), int)
    for t in p.tasks:
        count[t.rect.slices] += 1
    return (count == 1).all()


def _hot_spot(h=48, w=64):
    cost = np.ones((h, w))
    cost[8:24, 40:60] = 30.0
    return cost


@settings(max_examples=40, deadline=None)
@given(h=st.integers(1, 40), w=st.integers(1, 40), level=st.sampled_from([1, 2, 3]),
       tasks=st.integers(1, 20), min_size=st.integers(1, 12), seed=st.integers(0, 1000))
def test_partition__random_maps_and_sizes__tasks_cover_image_exactly_once(h, w, level, tasks, min_size, seed):
    cost = np.random.default_rng(seed).gamma(0.5, size=(h, w))
    p = partition(map_from_cost(cost), level=level, tasks=tasks, min_size=min_size)
    assert _covers_once(p)
    assert abs(sum(t.cost for t in p.tasks) - cost.sum()) < 1e-6 * max(1, cost.sum())
    for t in p.tasks:
        assert 0 <= t.neighbour_difference <= 1 and 0 <= t.complexity < 1


def test_partition__level3__balances_a_hot_spot_better_than_level1():
    m = map_from_cost(_hot_spot())
    one, three = (partition(m, level=lv, tasks=16, min_size=4) for lv in (1, 3))
    assert three.imbalance < one.imbalance


def test_partition__level2__joins_similar_neighbours_and_says_so():
    m = map_from_cost(_hot_spot())
    one, two = (partition(m, level=lv, tasks=16, min_size=4) for lv in (1, 2))
    assert len(two.tasks) < len(one.tasks)
    assert any("similar complexity" in note for note in two.left_out)


def test_partition__uniform_map__equal_tasks_and_zero_neighbour_difference():
    p = partition(uniform_map(64, 64), level=3, tasks=16, min_size=4)
    assert _covers_once(p)
    assert all(t.uniform and t.neighbour_difference < 1e-9 for t in p.tasks)
    assert p.imbalance < 1.2


def test_partition__all_zero_cost__one_task_no_division_by_zero():
    p = partition(map_from_cost(np.zeros((16, 16))), level=3, tasks=8)
    assert len(p.tasks) == 1 and p.tasks[0].complexity == 0.5


@pytest.mark.parametrize("h, w", [(1, 1), (1, 50), (50, 1), (2, 200)])
def test_partition__tiny_and_thin_images__valid_cover(h, w):
    p = partition(map_from_cost(np.random.default_rng(1).random((h, w))), level=3, tasks=8, min_size=1)
    assert _covers_once(p)


def test_partition__min_size_larger_than_image__one_task():
    p = partition(map_from_cost(_hot_spot()), level=3, tasks=16, min_size=1000)
    assert len(p.tasks) == 1 and p.tasks[0].rect.as_tuple() == (0, 0, 64, 48)


def test_partition__background_and_specular_masks__reported_as_left_out():
    cost = np.ones((32, 32))
    background = np.zeros((32, 32), bool)
    background[:16] = True
    delta = np.zeros((32, 32), bool)
    delta[20:, 20:] = True
    p = partition(map_from_cost(cost, background=background, delta=delta), level=1, tasks=4, min_size=8)
    assert any(t.background_only for t in p.tasks)
    assert any(t.specular_fraction > 0 for t in p.tasks)
    assert any("background-only" in note for note in p.left_out)


@pytest.mark.parametrize("kwargs", [dict(level=4), dict(tasks=0), dict(min_size=0), dict(similarity=2)])
def test_partition__bad_arguments__clear_value_error(kwargs):
    with pytest.raises(ValueError):
        partition(uniform_map(8, 8), **kwargs)


def test_map_from_cost__nan_cost__rejected():
    with pytest.raises(ValueError, match="finite"):
        map_from_cost(np.array([[1.0, np.nan]]))
