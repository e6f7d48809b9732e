"""The Master's sample plan (rules `samples`): from the pilots to samples per task. Pure.

    figures = task_figures(tasks, costs, pilot_data, pilot_spp=4)
    budget  = render_budget(time_budget=60, elapsed=3.1, agents=2)      # agent-seconds left
    plan    = allocate(figures, baseline_spp=256, budget_seconds=budget) (rules/sample_allocation)

Each task's cost of one sample of one pixel is the Analyst's map's cost density of the task,
calibrated to seconds by the pilots' measured time (all of them together: one pilot's time on a
small task is mostly fixed cost and load); its variance of one sample is the pilot's expected relMSE over
its pixels (from the pilot's two halves, render/sample_sums.pixel_error) times the pilot's
samples (the error of n samples is v / n). A task no pilot measured (its agent failed) takes the
median of the others: a plan for every task, always.

Per block (`per_block`, the default): within each task the pilot's per-pixel variance, pooled
per block of pixels and blurred, gives the task a shape (rules/pixel_allocation: samples per
block ~ sqrt(v_b / c_b), c the task's cost times the Analyst's cost map of it, uniform without
one) and the figures of that shape; at each award `sample_map_for` turns the shape and the
task's samples into the render-task's map, by whole packets of samples a pixel.
"""

from __future__ import annotations

import dataclasses
import math
import statistics
from typing import Mapping, Sequence

import numpy as np

from magarro.ontology.rendering import TaskCost, TaskOutline
from magarro.rules.pixel_allocation import BlockShape
from magarro.rules.sample_allocation import MAX_FACTOR, TaskFigures

# Of a `--time` budget, what is kept back for composing and writing the image (0.5-0.9 s at
# 640x480 here), and the share of the agents' time lost between tasks (auction rounds, uploads,
# the idle tail: 0.4-1.5% on the benchmarks' runs, docs/benchmarks.md). With 1.0 s + 1% and
# 0.97 a 75 s work ended at 72 s (4% of the budget unused).
COMPOSE_RESERVE_S = 0.8
COMPOSE_RESERVE_FRACTION = 0.005
AGENT_EFFICIENCY = 0.98
MAX_SCALE = 8.0          # at most 8x the pilots' plan for a task, however fast the agents turn out
MIN_SCALE = 0.25         # at least a quarter of it, however late
COST_SPREAD = 4.0        # a task's cost per sample within 4x of all pilots' pooled cost


def task_figures(tasks: Sequence[TaskOutline], costs: Mapping[str, TaskCost],
                 pilot_data: np.ndarray | None, *, pilot_spp: int,
                 per_block: bool = True) -> list[TaskFigures]:
    from magarro.render.block_cost import block_costs
    from magarro.render.sample_sums import W1, pixel_error

    # Per block, each measured task's variance is its shape's (below): the per-pixel relMSE of
    # the pilot is then not needed at all (computing it cost 38 of the 103 CPU ms between the
    # pilot and the first award, cornell 640x480).
    shaped = per_block and pilot_data is not None and pilot_spp >= 2
    rel = pixel_error(pilot_data) if pilot_data is not None and not shaped else None
    cost, variance = {}, {}
    for t in tasks:
        c = costs.get(t.task_id)
        if c is not None and c.profile_spp > 0:
            cost[t.task_id] = c.profile_seconds / (c.profile_spp * t.rect.size)
        if pilot_data is not None:
            r = t.rect
            if (pilot_data[r.y:r.y + r.height, r.x:r.x + r.width, W1] > 0).all():
                variance[t.task_id] = 0.0 if rel is None else \
                    float(rel[r.y:r.y + r.height, r.x:r.x + r.width].mean()) * pilot_spp
    # A pilot of a few samples on a small task is mostly a pass's fixed cost and the machine's
    # load: its own figure is noise (at 40x30, costs 10x apart made one task take 97 spp of a
    # baseline of 8; at 160x120, `--opt N` rendered 176% of the baseline's samples). So the
    # relative cost of the tasks comes from the Analyst's map (deterministic, ranks tile cost
    # 0.93-0.99), calibrated to seconds by all the pilots' time together; without a map, each
    # pilot's own cost, kept within COST_SPREAD of the pooled one.
    calibrated = _map_costs(tasks, costs)
    if calibrated is not None:
        cost = calibrated
    else:
        pooled = _pooled_cost(tasks, costs)
        if pooled is not None:
            cost = {k: min(pooled * COST_SPREAD, max(pooled / COST_SPREAD, v))
                    for k, v in cost.items()}
    fallback_cost = statistics.median(cost.values()) if cost else 1e-7
    shapes = {}
    if shaped and variance:
        # Per block: where the pilot measured a task, its samples spread over its blocks by
        # sqrt(v_b / c_b) and the task's figures become that shape's V' and C'
        # (rules/pixel_allocation), so the allocation between tasks is the per-block optimum.
        pixel_var = pixel_variance(pilot_data, pilot_spp)
        for t in tasks:
            if t.task_id in variance:
                seconds = cost.get(t.task_id, fallback_cost)
                shapes[t.task_id] = task_shape(pixel_var, t.rect,
                                               block_costs(t.cost_map, seconds, t.rect))
                variance[t.task_id] = shapes[t.task_id].variance
    fallback_var = statistics.median(variance.values()) if variance else 0.0
    return [TaskFigures(task_id=t.task_id, pixels=t.rect.size,
                        variance=variance.get(t.task_id, fallback_var),
                        cost=shapes[t.task_id].cost if t.task_id in shapes
                        else cost.get(t.task_id, fallback_cost),
                        done_spp=pilot_spp if t.task_id in variance else 0,
                        shape=shapes.get(t.task_id))
            for t in tasks]


def task_shape(pixel_var: np.ndarray, rect, cost: float | np.ndarray, *,
               cost_weight: float | None = None) -> BlockShape:
    """The block shape of the task over `rect` (the task's Rectangle): the pilot's per-pixel
    variance pooled per block (render/sample_map), blurred over the 3x3 blocks around (a
    block's few pilot samples are noisy), `cost` per block (a grid: render/block_cost) or the
    task's (uniform within it)."""
    from magarro.render.sample_map import block_size, pooled
    from magarro.rules.pixel_allocation import SHAPE_COST_WEIGHT, block_shape

    block = block_size(rect)
    v, pixels = pooled(pixel_var, rect, block)
    c = np.broadcast_to(np.asarray(cost, dtype=np.float64), v.shape)
    weight = SHAPE_COST_WEIGHT if cost_weight is None else cost_weight
    return dataclasses.replace(block_shape(_blur_blocks(v, pixels), c, pixels,
                                           cost_weight=weight), block=block)


def _blur_blocks(values: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """3x3 box blur of a block grid, each block weighted by its pixels (the cut edge blocks
    have fewer), edges repeated."""
    h, w = values.shape
    vp = np.pad(values * pixels, 1, mode="edge")
    pp = np.pad(pixels, 1, mode="edge")
    num = sum(vp[dy:dy + h, dx:dx + w] for dy in range(3) for dx in range(3))
    den = sum(pp[dy:dy + h, dx:dx + w] for dy in range(3) for dx in range(3))
    return num / np.maximum(den, 1e-12)


def sample_map_for(figure: TaskFigures | None, spp: int):
    """The task's SampleMap for `spp` samples a pixel on average (None: uniform, when the
    task has no shape or too few samples for a map's two per pixel)."""
    from magarro.ontology.rendering import SampleMap
    from magarro.rules.pixel_allocation import MIN_SAMPLES, block_counts

    if figure is None or figure.shape is None or spp < MIN_SAMPLES:
        return None
    shape = figure.shape
    counts = block_counts(shape.shape, spp)
    rows, columns = counts.shape
    return SampleMap(block=shape.block, rows=rows, columns=columns,
                     counts=tuple(int(c) for c in counts.ravel()))


def _map_costs(tasks: Sequence[TaskOutline], costs: Mapping[str, TaskCost]) -> dict | None:
    """Seconds per sample per pixel of every task: the map's cost density (`outline.cost` over
    its pixels) times one factor, so that the profiled tasks' predicted pilot time equals their
    measured one. None when the map or the pilots give nothing to go on."""
    if not tasks or any(t.cost <= 0 for t in tasks):
        return None
    density = {t.task_id: t.cost / t.rect.size for t in tasks}
    seconds = sum(costs[t.task_id].profile_seconds for t in tasks if t.task_id in costs)
    predicted = sum(density[t.task_id] * costs[t.task_id].profile_spp * t.rect.size
                    for t in tasks if t.task_id in costs)
    if seconds <= 0 or predicted <= 0:
        return None
    return {k: v * seconds / predicted for k, v in density.items()}


def _pooled_cost(tasks: Sequence[TaskOutline], costs: Mapping[str, TaskCost]) -> float | None:
    seconds = sum(costs[t.task_id].profile_seconds for t in tasks if t.task_id in costs)
    work = sum(costs[t.task_id].profile_spp * t.rect.size for t in tasks if t.task_id in costs)
    return seconds / work if work > 0 and seconds > 0 else None


def render_budget(*, time_budget: float, elapsed: float, agents: int,
                  end_seconds: float | None = None) -> float:
    """Agent-seconds of rendering left in a wall budget of `time_budget` s, `elapsed` spent."""
    if agents < 1:
        raise ValueError(f"need at least one agent, got {agents}")
    return wall_left(time_budget=time_budget, elapsed=elapsed,
                     end_seconds=end_seconds) * agents * AGENT_EFFICIENCY


def wall_left(*, time_budget: float, elapsed: float, end_seconds: float | None = None) -> float:
    """Wall seconds left for rendering: the budget less what is spent and the reserve, which is
    the work's end (compose, encode, ship: `end_seconds` as the Master expects it, else
    COMPOSE_RESERVE_S) plus COMPOSE_RESERVE_FRACTION of the budget, so that the image is in the
    client's hands at 0.995 of the budget give or take the noise of the last pass and the end."""
    reserve = (COMPOSE_RESERVE_S if end_seconds is None else end_seconds) \
        + COMPOSE_RESERVE_FRACTION * time_budget
    return max(0.0, time_budget - elapsed - reserve)


def samples_now(figures: Mapping[str, TaskFigures], planned: Mapping[str, int], task_id: str, *,
                open_ids: Sequence[str], busy_seconds: float, wall_left: float, agents: int,
                speed: float, baseline_spp: int) -> int:
    """Rules samples with `--time`: the samples (pilot included) of `task_id`, awarded now.

    `planned` is the allocation made from the pilots (its shape, sqrt(V/C), is what lowers the
    error). What is left of the wall budget (`wall_left` seconds, reserve taken off) times the
    agents, less the agent time of the tasks in flight (`busy_seconds`), is shared by this task
    and the open ones in that shape: every remaining task's planned samples beyond the pilot
    are scaled by one factor, at the pilot's costs times `speed` (measured over predicted
    seconds so far). Planned once and never revised, a work on this loaded machine ended in 43 s
    of a 95 s budget (the load fell after the pilot); revised per task by a fresh allocation,
    the first tasks that ran fast got 4-8x the samples of the later ones (noise in one task's
    time moved the whole plan). One factor for all keeps the shape and follows the speed.
    """
    if agents < 1:
        raise ValueError(f"need at least one agent, got {agents}")
    if not (math.isfinite(speed) and speed > 0):
        raise ValueError(f"speed must be finite and > 0, got {speed}")
    ids = [t for t in dict.fromkeys([task_id, *open_ids]) if t in figures and t in planned]
    own = figures[task_id]
    need = sum(figures[t].pixels * figures[t].cost * speed
               * max(0, planned[t] - figures[t].done_spp) for t in ids)
    capacity = max(0.0, wall_left * agents * AGENT_EFFICIENCY - max(0.0, busy_seconds))
    scale = min(MAX_SCALE, capacity / need) if need > 0 else MAX_SCALE
    extra = (planned[task_id] - own.done_spp) * scale
    # One agent renders this task: it cannot use more than the wall time left.
    most = wall_left * AGENT_EFFICIENCY / max(own.cost * own.pixels * speed, 1e-12)
    top = MAX_FACTOR * baseline_spp - own.done_spp
    # Never below a quarter of the pilots' plan: the last task, awarded when earlier ones took
    # longer than predicted, got 6 samples of its planned 400-600 (a starved region weighs on the
    # error more than a second over the budget).
    floor = MIN_SCALE * (planned[task_id] - own.done_spp)
    return own.done_spp + max(1, int(max(floor, min(extra, most, top))))


def pixel_variance(data: np.ndarray, spp: int) -> np.ndarray:
    """Per pixel (h, w), the relative variance of one sample from sums of `spp` samples: the
    squared difference of the two halves over 4 (the variance of their mean) times the
    samples, over the square of the image blurred 3x3 (+ eps, as relMSE): a pixel that the
    few pilot samples left dark by chance must not read as a huge relative error. 0 where a
    half has no samples. One difference per pixel is noisy: pool it (render/sample_map).

    Channel by channel on planes (one reciprocal per weight, not a divide per channel): the
    same figures in 26 against 52 CPU ms at 640x480 (strided reads of 3 channels of 8 were
    most of it), on the Master's path from the pilot to the first award."""
    from magarro.render.metrics import RELMSE_EPSILON
    from magarro.render.sample_sums import B, R, R1, W, W1

    planes = np.moveaxis(np.asarray(data), -1, 0).astype(np.float64, order="C")
    weight, odd_weight = planes[W], planes[W1]
    even_weight = weight - odd_weight
    both = (even_weight > 0) & (odd_weight > 0)
    inverse, even_inverse, odd_inverse = (_inverse(w) for w in (weight, even_weight, odd_weight))
    total = np.zeros(weight.shape)
    for c in range(B - R + 1):
        odd = planes[R1 + c] * odd_inverse
        spread = (planes[R + c] - planes[R1 + c]) * even_inverse - odd
        level = _box3_plane(planes[R + c] * inverse)
        total += spread * spread / (level * level + RELMSE_EPSILON)
    total *= spp / (4.0 * (B - R + 1))
    total[~both] = 0.0
    return total


def _inverse(weight: np.ndarray) -> np.ndarray:
    """1 / weight where weight > 0, else 0."""
    return np.divide(1.0, weight, out=np.zeros(weight.shape), where=weight > 0)


def _box3_plane(plane: np.ndarray) -> np.ndarray:
    """A 3x3 box blur of (h, w), edges repeated (separable: rows, then columns)."""
    padded = np.pad(plane, 1, mode="edge")
    h, w = plane.shape
    rows = padded[:, 0:w] + padded[:, 1:w + 1] + padded[:, 2:w + 2]
    return (rows[0:h] + rows[1:h + 1] + rows[2:h + 2]) / 9.0
