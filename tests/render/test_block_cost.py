"""The Analyst's cost map per block of a task (render/block_cost): pure policy and one real scene."""

import re

import numpy as np
import pytest

from magarro.ontology.rectangle import Rectangle
from magarro.ontology.rendering import CostMap, TaskOutline
from magarro.render.block_cost import (
    MAP_COST_EXPONENT, MIN_RELATIVE, block_costs, cost_map, with_cost_maps,
)

G = MAP_COST_EXPONENT


def test_cost_map__dear_right_half__relative_to_the_task_mean_one():
    # a 32x16 task whose right half costs 3x its left: blocks of 8, 2x4 of them, 0.5 and 1.5
    # of the task's mean, to the power G, in percent of their mean; coarsened by 2, one 16-px
    # block a half
    cost = np.ones((16, 40))
    cost[:, 16:] = 3.0
    m = cost_map(cost, Rectangle(0, 0, 32, 16))
    low, high = 0.5 ** G, 1.5 ** G
    left, right = round(200 * low / (low + high)), round(200 * high / (low + high))
    assert (m.block, m.rows, m.columns) == (8, 2, 4)
    assert np.reshape(m.costs, (2, 4)).tolist() == [[left, left, right, right]] * 2
    coarse = cost_map(cost, Rectangle(0, 0, 32, 16), coarsen=2)
    assert (coarse.block, coarse.rows, coarse.columns, coarse.costs) == (16, 1, 2, (left, right))


def test_cost_map__cut_edge_block__pixel_weighted_mean_one():
    # a 20-pixel-wide task: its last column of blocks holds 4 pixels, weighted so
    cost = np.ones((8, 20))
    cost[:, 16:] = 5.0
    m = cost_map(cost, Rectangle(0, 0, 20, 8))
    grid = np.array(m.costs)
    pixels = np.array([64.0, 64.0, 32.0])
    assert (pixels * grid).sum() / pixels.sum() == pytest.approx(100, abs=1)
    assert grid[2] == pytest.approx(5 ** G * grid[0], abs=3)


def test_cost_map__background_block__floored_not_free():
    cost = np.ones((8, 16))
    cost[:, :8] = 0.0
    grid = np.array(cost_map(cost, Rectangle(0, 0, 16, 8)).costs)
    # the floor is of the task's mean (half the dear block's cost), then the mean made 100 again
    assert grid[0] == pytest.approx((MIN_RELATIVE / 2) ** G * grid[1], abs=1)
    assert grid.mean() == pytest.approx(100, abs=1)


def test_cost_map__bad_input__clear_errors():
    with pytest.raises(ValueError, match="outside"):
        cost_map(np.ones((8, 8)), Rectangle(4, 0, 8, 8))
    with pytest.raises(ValueError, match="finite"):
        cost_map(np.full((8, 8), np.nan), Rectangle(0, 0, 8, 8))
    with pytest.raises(ValueError, match="factor"):
        cost_map(np.ones((8, 8)), Rectangle(0, 0, 8, 8), coarsen=0)
    with pytest.raises(ValueError, match="2x1 blocks has 3"):
        CostMap(block=8, rows=2, columns=1, costs=(100, 100, 100))
    with pytest.raises(ValueError, match="does not fit"):
        TaskOutline(task_id="t", rect=Rectangle(0, 0, 32, 8), complexity=0.5,
                    cost_map=CostMap(block=8, rows=1, columns=2, costs=(100, 100)))


def test_cost_map__on_the_wire__decoded_as_sent_out_of_range_refused():
    from magarro.ontology.language import ContentError
    from magarro.ontology.rendering import RENDERING, check

    cost = np.ones((16, 24))
    cost[:, 8:] = 2.0
    outline = TaskOutline(task_id="t", rect=Rectangle(0, 0, 24, 16), complexity=0.5,
                          cost_map=cost_map(cost, Rectangle(0, 0, 24, 16)))
    assert check(outline) is outline
    assert RENDERING.decode(RENDERING.encode(outline)) == outline
    bad = re.sub(r'"costs":\[(\d+)', r'"costs":[-\1', RENDERING.encode(outline))
    assert bad != RENDERING.encode(outline)
    with pytest.raises(ContentError, match="costs"):
        RENDERING.decode(bad)


def test_block_costs__map_scaled_by_the_task_seconds__uniform_without_one():
    rect = Rectangle(0, 0, 16, 8)
    m = CostMap(block=8, rows=1, columns=2, costs=(50, 150))
    assert block_costs(m, 2e-6, rect) == pytest.approx(np.array([[1e-6, 3e-6]]))
    assert block_costs(None, 2e-6, rect) == 2e-6
    assert block_costs(m, 2e-6, Rectangle(0, 0, 32, 8)) == 2e-6     # not this task's map
    odd = CostMap(block=12, rows=1, columns=2, costs=(50, 150))      # not whole sample blocks
    assert block_costs(odd, 2e-6, Rectangle(0, 0, 24, 8)) == 2e-6


def test_block_costs__coarse_map__each_cost_over_the_sample_blocks_it_covers():
    # a 40x24 task: sample blocks of 8 (3x5), the map's of 16 (2x3, the last cut)
    m = CostMap(block=16, rows=2, columns=3, costs=(10, 20, 30, 40, 50, 60))
    grid = block_costs(m, 1.0, Rectangle(0, 0, 40, 24))
    assert (grid * 100).round().tolist() == [[10, 10, 20, 20, 30], [10, 10, 20, 20, 30],
                                             [40, 40, 50, 50, 60]]


def test_with_cost_maps__too_big_for_the_message__coarsened_then_left_out():
    cost = np.random.default_rng(0).random((64, 64)) + 0.5
    tasks = (TaskOutline(task_id="a", rect=Rectangle(0, 0, 64, 32), complexity=0.5),
             TaskOutline(task_id="b", rect=Rectangle(0, 32, 64, 32), complexity=0.5))

    def numbers(ts):
        return sum(len(t.cost_map.costs) for t in ts)

    fine = with_cost_maps(tasks, cost, lambda ts: True)
    assert [t.cost_map.block for t in fine] == [8, 8] and numbers(fine) == 64
    coarse = with_cost_maps(tasks, cost, lambda ts: numbers(ts) <= 16)
    assert [t.cost_map.block for t in coarse] == [16, 16] and coarse[0].rect == tasks[0].rect
    assert with_cost_maps(tasks, cost, lambda ts: False) == tasks


@pytest.fixture(scope="module")
def hetero():
    from magarro.render.scene import load_scene
    from magarro.scenes import Baseline

    return load_scene("hetero", width=64, height=48, baseline=Baseline(spp=16, max_depth=8))


def test_cost_map__hetero_analysis_map__sky_blocks_cheaper_than_the_stage(hetero):
    # real Mitsuba: the top rows of hetero see only sky (one missed ray a sample), the stage
    # below them bounces; the cost map of the whole image ranks them so
    from magarro.render.importance import analysis_map

    imap = analysis_map(hetero)
    m = cost_map(imap.cost, Rectangle(0, 0, 64, 48))
    grid = np.reshape(m.costs, (m.rows, m.columns))
    assert imap.background[:8].mean() > 0.9
    assert grid[0].max() < 0.5 * np.median(grid[2:])


def test_path_counts__reduce_max__a_pixels_dearest_path_at_least_its_mean(hetero):
    # the analysis map's own pass (64x48, 4 paths a pixel: its kernels are compiled already)
    mean = hetero.path_counts(64, 48, spp=4, max_depth=8, seed=3).cost()
    dearest = hetero.path_counts(64, 48, spp=4, max_depth=8, seed=3, reduce="max").cost()
    stage = ~hetero.surface_masks(64, 48).background
    assert (dearest >= mean - 1e-9).all() and dearest[stage].mean() > 1.2 * mean[stage].mean()
    with pytest.raises(ValueError, match="reduce"):
        hetero.path_counts(16, 12, spp=16, max_depth=8, reduce="median")
