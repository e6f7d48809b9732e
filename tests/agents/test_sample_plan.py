"""The Master's sample plan: pilot sums and profiles to task figures, budgets; composition of
sums. Pure (numpy, no SPADE, no Mitsuba)."""

import numpy as np
import pytest

from magarro.agents.master_composition import compose_sums
from magarro.agents.sample_plan import render_budget, task_figures
from magarro.ontology.rendering import BlobRef, Rectangle, TaskCost, TaskOutline, TileResult, TileSpec
from magarro.render.sample_sums import CHANNELS, estimated_relmse

W, H = 8, 4
SHA = "a" * 64


def _outline(task_id, x, width):
    return TaskOutline(task_id=task_id, rect=Rectangle(x=x, y=0, width=width, height=H),
                       complexity=0.5)


def _pilot(noise_left, noise_right, spp=4, seed=0):
    """Sums whose two halves differ by the given noise (left and right half of the image)."""
    rng = np.random.default_rng(seed)
    data = np.zeros((H, W, CHANNELS))
    for x in range(W):
        noise = noise_left if x < W // 2 else noise_right
        for y in range(H):
            even, odd = 1 + noise * rng.standard_normal(3), 1 + noise * rng.standard_normal(3)
            half = spp / 2
            data[y, x, 0:3] = (even + odd) * half
            data[y, x, 3] = spp
            data[y, x, 4:7] = odd * half
            data[y, x, 7] = half
    return data


def test_task_figures__noisier_task__higher_variance_cost_per_sample_pixel():
    tasks = [_outline("l", 0, 4), _outline("r", 4, 4)]
    costs = {"l": TaskCost(task_id="l", cost=1.0, profile_seconds=0.016, profile_spp=4),
             "r": TaskCost(task_id="r", cost=1.0, profile_seconds=0.032, profile_spp=4)}
    figures = {f.task_id: f for f in task_figures(tasks, costs, _pilot(0.1, 0.4), pilot_spp=4)}
    assert figures["r"].variance > 8 * figures["l"].variance
    assert figures["l"].cost == pytest.approx(0.016 / (4 * 16))
    assert figures["r"].cost == pytest.approx(2 * figures["l"].cost)
    assert figures["l"].done_spp == 4


def test_task_figures__variance__error_of_pilot_times_its_samples():
    # halves differ by sigma per channel: the pilot's relMSE is about sigma^2 / 2 / 4 * ... and
    # v = relMSE * spp, the same whatever the pilot's samples
    tasks = [_outline("a", 0, 8)]
    costs = {"a": TaskCost(task_id="a", cost=1.0, profile_seconds=0.01, profile_spp=4)}
    v4 = task_figures(tasks, costs, _pilot(0.2, 0.2, spp=4), pilot_spp=4)[0].variance
    v16 = task_figures(tasks, costs, _pilot(0.1, 0.1, spp=16), pilot_spp=16)[0].variance
    assert v4 == pytest.approx(v16, rel=0.5)


def test_task_figures__task_without_pilot__median_figures_no_pilot_samples():
    tasks = [_outline("a", 0, 4), _outline("b", 4, 4)]
    pilot = _pilot(0.2, 0.2)
    pilot[:, 4:] = 0                                   # b's agent failed: no pilot there
    costs = {"a": TaskCost(task_id="a", cost=1.0, profile_seconds=0.01, profile_spp=4)}
    figures = {f.task_id: f for f in task_figures(tasks, costs, pilot, pilot_spp=4)}
    assert figures["b"].variance == figures["a"].variance and figures["b"].done_spp == 0
    assert figures["b"].cost == figures["a"].cost
    none = task_figures(tasks, {}, None, pilot_spp=4)
    assert all(f.variance == 0 and f.cost > 0 for f in none)


def test_render_budget__wall_budget__agents_times_what_is_left_less_reserve():
    from magarro.agents.sample_plan import AGENT_EFFICIENCY, COMPOSE_RESERVE_S

    assert render_budget(time_budget=60, elapsed=10, agents=2) == pytest.approx(
        (60 - 10 - COMPOSE_RESERVE_S - 0.3) * 2 * AGENT_EFFICIENCY)
    assert render_budget(time_budget=5, elapsed=10, agents=2) == 0.0
    with pytest.raises(ValueError, match="agent"):
        render_budget(time_budget=5, elapsed=0, agents=0)


def _tile(task_id, x, width, *, band=0, region=None):
    rect = Rectangle(x=x, y=0, width=width, height=H)
    spec = TileSpec(scene_sha256=SHA, image_width=W, image_height=H, rect=rect, band=band, spp=4,
                    max_depth=8, seed=1, variant="llvm_ad_rgb")
    ref = BlobRef(url="http://localhost/blobs/" + SHA, sha256=SHA, size=1)
    return TileResult(work_id="w", task_id=task_id, spec=spec, tile=ref, t_real=0.1,
                      region=region or spec.tile)


def test_compose_sums__two_tasks_overlapping_reach__added_exactly():
    # t0 covers x 0..4 with its sums over x 0..6 (the filter's reach), t1 x 4..8 over 2..8
    whole = _pilot(0.1, 0.1, seed=3)
    a, b = np.zeros_like(whole), np.zeros_like(whole)
    a[:, :6], b[:, 2:] = whole[:, :6] * 0.5, whole[:, 2:] * 0.5
    a[:, :2] *= 2
    b[:, 6:] *= 2
    tiles = [(_tile("0", 0, 4, region=Rectangle(x=0, y=0, width=6, height=H)), a[:, :6].astype(np.float32)),
             (_tile("1", 4, 4, region=Rectangle(x=2, y=0, width=6, height=H)), b[:, 2:].astype(np.float32))]
    composed = compose_sums(tiles, W, H)
    assert composed.mode == "sums" and composed.uncovered_pixels == 0
    expected = whole[..., :3] / whole[..., 3:4]
    assert np.allclose(composed.image, expected, rtol=1e-5)
    assert composed.estimated_error == pytest.approx(estimated_relmse(whole), rel=1e-4)


def test_compose_sums__pilot_added__weights_sum():
    from magarro.render.sample_sums import SumsAccumulator

    pilot = SumsAccumulator(W, H)
    pilot.data += _pilot(0.1, 0.1, seed=1)
    task = _pilot(0.1, 0.1, seed=2).astype(np.float32)
    composed = compose_sums([(_tile("0", 0, W), task)], W, H, pilot=pilot)
    assert np.allclose(composed.image, ((pilot.data + task)[..., :3] / (pilot.data + task)[..., 3:4]),
                       rtol=1e-5)


def test_compose_sums__a_band__blended_across_bands_not_added():
    data = _pilot(0.0, 0.0).astype(np.float32)
    tiles = [(_tile("0", 0, 4, band=1), data[:, :5]), (_tile("1", 4, 4, band=1), data[:, 3:])]
    composed = compose_sums(tiles, W, H)
    assert composed.mode == "bands" and composed.estimated_error is None
    assert np.allclose(composed.image, 1.0) and composed.band_seconds >= 0


def test_compose_sums__nan_sums__refused():
    data = _pilot(0.1, 0.1).astype(np.float32)
    data[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        compose_sums([(_tile("0", 0, W), data)], W, H)


def _figures(n, cost=1e-6, pixels=1000, done=4):
    from magarro.rules.sample_allocation import TaskFigures

    return {str(i): TaskFigures(task_id=str(i), pixels=pixels, variance=1.0, cost=cost, done_spp=done)
            for i in range(n)}


def test_samples_now__time_left__shared_in_the_pilots_shape():
    # 4 open tasks planned 104, 204, 404, 804 spp (pilot 4); 1 agent, 5 s left: every task's
    # extra samples scaled by one factor so that all of them fit 5 * 0.98 agent-seconds
    from magarro.agents.sample_plan import AGENT_EFFICIENCY, samples_now

    figures = _figures(4)
    planned = {"0": 104, "1": 204, "2": 404, "3": 804}
    extra = sum(v - 4 for v in planned.values())          # 1500 samples of 1e-3 s
    scale = 5 * AGENT_EFFICIENCY / (extra * 1e-3)
    for task, n in planned.items():
        others = [t for t in planned if t != task]
        spp = samples_now(figures, planned, task, open_ids=others, busy_seconds=0.0,
                          wall_left=5.0, agents=1, speed=1.0, baseline_spp=1000)
        assert spp == 4 + int((n - 4) * scale)


def test_samples_now__agents_faster_than_the_pilot_said__more_samples():
    from magarro.agents.sample_plan import samples_now

    figures, planned = _figures(2), {"0": 104, "1": 104}
    kwargs = dict(open_ids=["1"], busy_seconds=0.0, wall_left=0.1, agents=1, baseline_spp=1000)
    slow = samples_now(figures, planned, "0", speed=1.0, **kwargs)
    fast = samples_now(figures, planned, "0", speed=0.5, **kwargs)
    assert fast - 4 == pytest.approx(2 * (slow - 4), rel=0.02)


def test_samples_now__tasks_in_flight_or_no_time__their_share_taken_off_at_least_one_more():
    from magarro.agents.sample_plan import samples_now

    figures, planned = _figures(1), {"0": 404}
    common = dict(open_ids=[], agents=1, speed=1.0, baseline_spp=1000)
    free = samples_now(figures, planned, "0", busy_seconds=0.0, wall_left=0.5, **common)
    busy = samples_now(figures, planned, "0", busy_seconds=0.25, wall_left=0.5, **common)
    assert busy - 4 == pytest.approx((free - 4) * (0.49 - 0.25) / 0.49, rel=0.02)
    late = samples_now(figures, planned, "0", busy_seconds=5.0, wall_left=0.0, **common)
    assert late == 4 + 100                      # a quarter of the plan, not starved
    with pytest.raises(ValueError, match="speed"):
        samples_now(figures, planned, "0", open_ids=[], busy_seconds=0, wall_left=1, agents=1,
                    speed=float("nan"), baseline_spp=8)


def test_samples_now__last_task__no_more_than_one_agent_can_render_in_the_time_left():
    from magarro.agents.sample_plan import AGENT_EFFICIENCY, samples_now

    spp = samples_now(_figures(1), {"0": 2004}, "0", open_ids=[], busy_seconds=0.0,
                      wall_left=1.0, agents=4, speed=1.0, baseline_spp=100000)
    assert spp == 4 + int(AGENT_EFFICIENCY / 1e-3)


def test_task_figures__one_pilot_time_mostly_noise__cost_kept_within_4x_of_the_pooled():
    tasks = [_outline("a", 0, 4), _outline("b", 4, 4)]
    costs = {"a": TaskCost(task_id="a", cost=1.0, profile_seconds=1.0, profile_spp=4),
             "b": TaskCost(task_id="b", cost=1.0, profile_seconds=1e-6, profile_spp=4)}
    figures = {f.task_id: f for f in task_figures(tasks, costs, _pilot(0.1, 0.1), pilot_spp=4)}
    pooled = (1.0 + 1e-6) / (4 * 32)
    assert figures["b"].cost == pytest.approx(pooled / 4)
    assert figures["a"].cost == pytest.approx(1.0 / 64)


def test_task_figures__map_costs__relative_from_the_map_seconds_from_all_pilots():
    # the map says b costs 3x a per pixel; the pilots' times (noisy: b measured as cheap) only
    # set the scale: together they predict the pilots' total time
    tasks = [TaskOutline(task_id="a", rect=Rectangle(x=0, y=0, width=4, height=H), complexity=0.5,
                         cost=1.0),
             TaskOutline(task_id="b", rect=Rectangle(x=4, y=0, width=4, height=H), complexity=0.5,
                         cost=3.0)]
    costs = {"a": TaskCost(task_id="a", cost=1.0, profile_seconds=0.030, profile_spp=4),
             "b": TaskCost(task_id="b", cost=1.0, profile_seconds=0.010, profile_spp=4)}
    figures = {f.task_id: f for f in task_figures(tasks, costs, _pilot(0.1, 0.1), pilot_spp=4)}
    assert figures["b"].cost == pytest.approx(3 * figures["a"].cost)
    predicted = sum(figures[t].cost * 4 * 16 for t in "ab")
    assert predicted == pytest.approx(0.040)


def _noisy_blocks(spp=8, seed=4):
    """Sums of a 32x16 image, halves differing by 0.05 left of x = 16 and 0.4 right of it."""
    rng = np.random.default_rng(seed)
    h, w = 16, 32
    data = np.zeros((h, w, CHANNELS))
    noise = np.where(np.arange(w) < 16, 0.05, 0.4)[None, :, None]
    even = 1 + noise * rng.standard_normal((h, w, 3))
    odd = 1 + noise * rng.standard_normal((h, w, 3))
    data[..., 0:3] = (even + odd) * spp / 2
    data[..., 3] = spp
    data[..., 4:7] = odd * spp / 2
    data[..., 7] = spp / 2
    return data


def test_task_figures__per_block__noisy_half_of_a_task_gets_more_samples_figures_improve():
    # one task over both halves: its shape gives the noisy blocks more samples (sqrt of the
    # variance ratio 64: 8x, bounded and blurred), and its effective variance V' is
    # below the task's mean variance (what the same cost buys with the shape)
    from magarro.agents.sample_plan import sample_map_for

    data = _noisy_blocks()
    outline = TaskOutline(task_id="t", rect=Rectangle(x=0, y=0, width=32, height=16),
                          complexity=0.5)
    costs = {"t": TaskCost(task_id="t", cost=1.0, profile_seconds=0.05, profile_spp=8)}
    flat, = task_figures([outline], costs, data, pilot_spp=8, per_block=False)
    shaped, = task_figures([outline], costs, data, pilot_spp=8)
    assert flat.shape is None and shaped.shape is not None
    assert shaped.variance * shaped.cost < 0.8 * flat.variance * flat.cost
    sample_map = sample_map_for(shaped, 100)
    counts = np.array(sample_map.counts).reshape(sample_map.rows, sample_map.columns)
    assert (sample_map.block, counts.shape) == (8, (2, 4))
    # the blur over 3x3 blocks brings the blocks next to the edge closer; the far ones keep it
    assert counts[:, 3].min() > 3 * counts[:, 0].max()
    assert (np.diff(counts, axis=1) > 0).all()
    assert counts.mean() == pytest.approx(100, rel=0.02)
    assert sample_map_for(shaped, 1) is None and sample_map_for(flat, 100) is None


def test_task_figures__cost_map__dear_blocks_get_fewer_samples_cost_figure_follows():
    # equal noise everywhere; the Analyst's cost map says the right half costs 4x the left a
    # sample: the shape gives it (1/4)^(w/2) of the left's samples a pixel (w the shape's cost
    # weight), and the task's cost figure C' is what that shape spends (below the task's mean
    # cost: fewer dear samples)
    from magarro.agents.sample_plan import sample_map_for
    from magarro.ontology.rendering import CostMap
    from magarro.rules.pixel_allocation import SHAPE_COST_WEIGHT

    rng = np.random.default_rng(2)
    even, odd = (1 + 0.2 * rng.standard_normal((16, 32, 3)) for _ in range(2))
    data = np.zeros((16, 32, CHANNELS))
    data[..., 0:3], data[..., 3] = (even + odd) * 4, 8
    data[..., 4:7], data[..., 7] = odd * 4, 4
    plain = TaskOutline(task_id="t", rect=Rectangle(x=0, y=0, width=32, height=16),
                        complexity=0.5)
    mapped = TaskOutline(task_id="t", rect=plain.rect, complexity=0.5,
                         cost_map=CostMap(block=8, rows=2, columns=4,
                                          costs=(40, 40, 160, 160) * 2))
    costs = {"t": TaskCost(task_id="t", cost=1.0, profile_seconds=0.05, profile_spp=8)}
    flat, = task_figures([plain], costs, data, pilot_spp=8)
    shaped, = task_figures([mapped], costs, data, pilot_spp=8)
    counts = np.array(sample_map_for(shaped, 256).counts).reshape(2, 4)
    flat_counts = np.array(sample_map_for(flat, 256).counts).reshape(2, 4)
    ratio = counts[:, :2].mean() / counts[:, 2:].mean()
    assert ratio == pytest.approx(4 ** (SHAPE_COST_WEIGHT / 2), rel=0.12) and ratio > 1.2
    assert np.ptp(flat_counts) <= 64
    assert shaped.cost < 0.95 * flat.cost


def test_pixel_variance__random_sums_some_half_empty__halves_spread_over_blurred_level():
    # the per-pixel variance as its definition says, pixel by pixel: (even - odd)^2 / 4 * spp
    # over (3x3-blurred image)^2 + eps, channel mean; 0 where a half has no samples (here: no
    # odd samples in row 0, none at all in one pixel)
    from magarro.agents.sample_plan import pixel_variance
    from magarro.render.metrics import RELMSE_EPSILON

    rng = np.random.default_rng(7)
    h, w, spp = 6, 9, 8
    data = np.zeros((h, w, CHANNELS))
    even, odd = rng.uniform(0.0, 2.0, (h, w, 3)), rng.uniform(0.0, 2.0, (h, w, 3))
    data[..., 0:3], data[..., 3] = (even + odd) * spp / 2, spp
    data[..., 4:7], data[..., 7] = odd * spp / 2, spp / 2
    data[0, :, 4:8] = 0.0
    data[0, :, 0:3] = even[0] * spp / 2
    data[0, :, 3] = spp / 2
    data[3, 4] = 0.0
    image = np.where(data[..., 3:4] > 0, data[..., 0:3] / np.maximum(data[..., 3:4], 1e-300), 0)
    padded = np.pad(image, ((1, 1), (1, 1), (0, 0)), mode="edge")
    expected = np.zeros((h, w))
    for y in range(h):
        for x in range(w):
            if data[y, x, 7] <= 0 or data[y, x, 3] - data[y, x, 7] <= 0:
                continue
            e = (data[y, x, 0:3] - data[y, x, 4:7]) / (data[y, x, 3] - data[y, x, 7])
            o = data[y, x, 4:7] / data[y, x, 7]
            level = padded[y:y + 3, x:x + 3].mean(axis=(0, 1))
            expected[y, x] = ((e - o) ** 2 / 4 * spp / (level ** 2 + RELMSE_EPSILON)).mean()
    got = pixel_variance(data, spp)
    assert got.shape == (h, w)
    np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-15)
    assert (got[0] == 0).all() and got[3, 4] == 0 and (got[1:] > 0).sum() == (h - 1) * w - 1


def test_task_figures__per_block_or_not__same_measured_tasks_and_costs():
    # the per-block figures skip the pixels' relMSE (the shapes give the variance), not the
    # check of which tasks the pilot measured: a task without pilot samples takes the median
    # in both ways
    tasks = [_outline("a", 0, 4), _outline("b", 4, 4)]
    pilot = _pilot(0.2, 0.4, spp=4)
    pilot[:, 4:] = 0
    costs = {"a": TaskCost(task_id="a", cost=1.0, profile_seconds=0.01, profile_spp=4)}
    flat = {f.task_id: f for f in task_figures(tasks, costs, pilot, pilot_spp=4, per_block=False)}
    shaped = {f.task_id: f for f in task_figures(tasks, costs, pilot, pilot_spp=4)}
    for figures in (flat, shaped):
        assert figures["a"].done_spp == 4 and figures["b"].done_spp == 0
        assert figures["b"].variance == figures["a"].variance > 0
    assert shaped["a"].shape is not None and flat["a"].shape is None
