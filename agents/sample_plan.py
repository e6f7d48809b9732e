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

import statistics
from typing import Mapping, Sequence

import numpy as np

from magarro.ontology.rendering import TaskCost, TaskOutline
from magarro.rules.sample_allocation import TaskFigures

# Of a `--time` budget, what is kept back for composing and writing the image, and the share of
# the agents' time lost between tasks (auction rounds, uploads): measured below 1% and 3% on the
# benchmarks' runs (docs/benchmarks.md); kept generous, since a budget overrun is the worse error.
COMPOSE_RESERVE_S = 0.3
COMPOSE_RESERVE_FRACTION = 0.02
AGENT_EFFICIENCY = 0.95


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
    reserve = COMPOSE_RESERVE_S + COMPOSE_RESERVE_FRACTION * time_budget
    return max(0.0, (time_budget - elapsed - reserve) * agents * AGENT_EFFICIENCY)
