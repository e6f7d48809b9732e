"""The Master's sample plan (rules `samples`): from the pilots to samples per task. Pure.

    figures = task_figures(tasks, costs, pilot_data, pilot_spp=4)
    budget  = render_budget(time_budget=60, elapsed=3.1, agents=2)      # agent-seconds left
    plan    = allocate(figures, baseline_spp=256, budget_seconds=budget) (rules/sample_allocation)

Each task's cost of one sample of one pixel is its pilot's seconds over its pilot's samples and
pixels, on the agent that ran it; its variance of one sample is the pilot's expected relMSE over
its pixels (from the pilot's two halves, render/sample_sums.pixel_error) times the pilot's
samples (the error of n samples is v / n). A task no pilot measured (its agent failed) takes the
median of the others: a plan for every task, always.
"""

from __future__ import annotations

import math
import statistics
from typing import Mapping, Sequence

import numpy as np

from magarro.ontology.rendering import TaskCost, TaskOutline
from magarro.rules.sample_allocation import TaskFigures

# Of a `--time` budget, what is kept back for composing and writing the image (0.5-0.9 s at
# 640x480 here), and the share of the agents' time lost between tasks (auction rounds, uploads,
# the idle tail: 0.4-1.5% on the benchmarks' runs, docs/benchmarks.md). With 1.0 s + 1% and
# 0.97 a 75 s work ended at 72 s (4% of the budget unused).
COMPOSE_RESERVE_S = 0.8
COMPOSE_RESERVE_FRACTION = 0.005
AGENT_EFFICIENCY = 0.98


def task_figures(tasks: Sequence[TaskOutline], costs: Mapping[str, TaskCost],
                 pilot_data: np.ndarray | None, *, pilot_spp: int) -> list[TaskFigures]:
    from magarro.render.sample_sums import W1, pixel_error

    rel = pixel_error(pilot_data) if pilot_data is not None else None
    cost, variance = {}, {}
    for t in tasks:
        c = costs.get(t.task_id)
        if c is not None and c.profile_spp > 0:
            cost[t.task_id] = c.profile_seconds / (c.profile_spp * t.rect.size)
        if rel is not None:
            r = t.rect
            if (pilot_data[r.y:r.y + r.height, r.x:r.x + r.width, W1] > 0).all():
                error = float(rel[r.y:r.y + r.height, r.x:r.x + r.width].mean())
                variance[t.task_id] = error * pilot_spp
    fallback_cost = statistics.median(cost.values()) if cost else 1e-7
    fallback_var = statistics.median(variance.values()) if variance else 0.0
    return [TaskFigures(task_id=t.task_id, pixels=t.rect.size,
                        variance=variance.get(t.task_id, fallback_var),
                        cost=cost.get(t.task_id, fallback_cost),
                        done_spp=pilot_spp if t.task_id in variance else 0)
            for t in tasks]


def render_budget(*, time_budget: float, elapsed: float, agents: int) -> float:
    """Agent-seconds of rendering left in a wall budget of `time_budget` s, `elapsed` spent."""
    if agents < 1:
        raise ValueError(f"need at least one agent, got {agents}")
    return wall_left(time_budget=time_budget, elapsed=elapsed) * agents * AGENT_EFFICIENCY


def wall_left(*, time_budget: float, elapsed: float) -> float:
    """Wall seconds left for rendering: the budget less what is spent and the reserve."""
    reserve = COMPOSE_RESERVE_S + COMPOSE_RESERVE_FRACTION * time_budget
    return max(0.0, time_budget - elapsed - reserve)


def samples_now(figures: Mapping[str, TaskFigures], task_id: str, *, open_ids: Sequence[str],
                busy_seconds: float, wall_left: float, agents: int, speed: float,
                baseline_spp: int) -> int:
    """Rules samples with `--time`: the samples (pilot included) of `task_id`, awarded now.

    The open tasks (`open_ids`, and this one) share what the agents have left of the wall budget
    (`wall_left` seconds, reserve already taken off) once the tasks in flight are done
    (`busy_seconds` of agent time), at the pilot's costs times `speed`, the ratio of measured to
    predicted seconds of the tasks finished so far. Planned once from the pilots alone, a work
    on this loaded machine ended in 43 s of a 95 s budget (the load fell after the pilot): so
    each award plans again from what is left, and the last tasks end the work on time.
    """
    if agents < 1:
        raise ValueError(f"need at least one agent, got {agents}")
    if not (math.isfinite(speed) and speed > 0):
        raise ValueError(f"speed must be finite and > 0, got {speed}")
    from dataclasses import replace

    from magarro.rules.sample_allocation import allocate

    ids = list(dict.fromkeys([task_id, *open_ids]))
    scaled = [replace(figures[t], cost=figures[t].cost * speed) for t in ids if t in figures]
    capacity = max(0.0, wall_left * agents * AGENT_EFFICIENCY - max(0.0, busy_seconds))
    plan = allocate(scaled, baseline_spp=baseline_spp, budget_seconds=capacity)
    # One agent renders this task: it cannot use more than the wall time left.
    own = next(f for f in scaled if f.task_id == task_id)
    most = own.done_spp + int(wall_left * AGENT_EFFICIENCY / max(own.cost * own.pixels, 1e-12))
    return max(own.done_spp + 1, min(plan.spp[task_id], most))
