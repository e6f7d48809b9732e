"""The default rule set (`--rules samples`): samples per task where they lower the error most.

Pure (numpy only). For task i with p_i pixels, v_i its relative variance of one sample (per
pixel, mean over its pixels, times the film filter's factor) and c_i its cost of one sample of
one pixel (seconds, from the pilot), n_i samples per pixel give

    error  E = sum_i p_i v_i / n_i / P        (the expected relMSE of the image, P pixels)
    cost   T = sum_i p_i c_i n_i

Minimising E for a given T (Lagrange) gives n_i = lam * sqrt(v_i / c_i): samples go where the
variance is high and the sample cheap. Allocating by variance alone (n_i ~ v_i, or ~ sqrt(v_i)
ignoring cost) spends the budget on expensive pixels and measured worse than uniform
(docs/measured-facts.md#sample-allocation).
Each n_i is clamped to [the pilot's samples + 1, `MAX_FACTOR` x the baseline]: a pilot of a few
samples can miss a rare bright path, and a task never gets fewer samples than it already has.
`lam` is found by bisection, for a time budget (cost of the samples still to render) and/or a
target error (the smallest lam that reaches it; with both, the one that stops first).

Depth is never cut and roulette starts where the scene says: every setting this rule set makes
is unbiased, so the tasks' sums add into one seamless image (render/sample_sums.py).

`--opt` sets the budget as a share of the baseline's cost (all pixels at the baseline samples):
`LEVEL_BUDGET` below.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

MAX_FACTOR = 16
LEVEL_BUDGET = {"VS": 1.0, "S": 0.85, "N": 0.7, "B": 0.55, "VB": 0.4}


@dataclass(frozen=True, kw_only=True)
class TaskFigures:
    """One task as the pilot measured it."""

    task_id: str
    pixels: int
    variance: float        # relative variance of one sample, filter factor included
    cost: float            # seconds of one sample of one pixel
    done_spp: int = 0      # samples per pixel already in the image (the pilot)
    shape: object = None   # rules.pixel_allocation.BlockShape: how the task's samples spread
                           # over its blocks (variance and cost are then its V' and C')

    def __post_init__(self) -> None:
        for name in ("variance", "cost"):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"task {self.task_id}: {name} must be finite and >= 0, got {value}")
        if self.pixels < 1:
            raise ValueError(f"task {self.task_id}: pixels must be >= 1, got {self.pixels}")


@dataclass(frozen=True, kw_only=True)
class Allocation:
    spp: Mapping[str, int]            # total samples per pixel of each task (pilot included)
    estimated_error: float            # E of the allocation
    seconds: float                    # T of the samples still to render
    uniform_error: float              # E of the same T spent uniformly (what plain sampling gets)


def estimated_error(tasks: Sequence[TaskFigures], spp: Mapping[str, float]) -> float:
    total = sum(t.pixels for t in tasks)
    return sum(t.pixels * t.variance / max(spp[t.task_id], 1e-9) for t in tasks) / max(total, 1)


def remaining_cost(tasks: Sequence[TaskFigures], spp: Mapping[str, float]) -> float:
    return sum(t.pixels * t.cost * max(0.0, spp[t.task_id] - t.done_spp) for t in tasks)


def level_budget(level: str, tasks: Sequence[TaskFigures], baseline_spp: int) -> float:
    """Seconds left to render at `--opt level`: its share of the baseline's cost, less the pilot."""
    if level not in LEVEL_BUDGET:
        raise ValueError(f"unknown optimisation level {level!r} (one of {', '.join(LEVEL_BUDGET)})")
    whole = sum(t.pixels * t.cost * baseline_spp for t in tasks)
    spent = sum(t.pixels * t.cost * t.done_spp for t in tasks)
    return max(0.0, LEVEL_BUDGET[level] * whole - spent)


def allocate(tasks: Sequence[TaskFigures], *, baseline_spp: int, budget_seconds: float | None = None,
             target_error: float | None = None) -> Allocation:
    """Samples per task for the budget and/or target (see module docstring); at least one."""
    if not tasks:
        raise ValueError("no task to allocate samples to")
    if budget_seconds is None and target_error is None:
        raise ValueError("allocate needs a time budget, a target error, or both")
    if budget_seconds is not None and not (math.isfinite(budget_seconds) and budget_seconds >= 0):
        raise ValueError(f"the time budget must be finite and >= 0, got {budget_seconds}")
    if target_error is not None and not (math.isfinite(target_error) and target_error > 0):
        raise ValueError(f"the target error must be finite and > 0, got {target_error}")
    lo = {t.task_id: t.done_spp + 1 for t in tasks}
    hi = {t.task_id: max(lo[t.task_id], MAX_FACTOR * baseline_spp) for t in tasks}
    cheap = min((t.cost for t in tasks if t.cost > 0), default=1.0)
    if all(t.variance == 0 for t in tasks):
        # Nothing tells the tasks apart: every sample weighs the same, so spread them evenly.
        shape = {t.task_id: 1.0 for t in tasks}
    else:
        shape = {t.task_id: math.sqrt(t.variance / max(t.cost, cheap * 1e-3)) for t in tasks}

    def at(lam: float) -> dict[str, float]:
        return {k: min(hi[k], max(lo[k], lam * shape[k])) for k in shape}

    lams = []
    if budget_seconds is not None:
        lams.append(_bisect(lambda lam: remaining_cost(tasks, at(lam)) <= budget_seconds))
    if target_error is not None:
        lams.append(_first(lambda lam: estimated_error(tasks, at(lam)) <= target_error))
    chosen = at(min(lams))
    spp = {k: max(lo[k], int(round(v))) for k, v in chosen.items()}
    seconds = remaining_cost(tasks, spp)
    return Allocation(spp=spp, estimated_error=estimated_error(tasks, spp), seconds=seconds,
                      uniform_error=estimated_error(tasks, _uniform(tasks, seconds)))


def _uniform(tasks: Sequence[TaskFigures], seconds: float) -> dict[str, float]:
    """The same seconds spread as plain sampling does: one sample count over all pixels."""
    spent = sum(t.pixels * t.cost * t.done_spp for t in tasks)
    per_spp = sum(t.pixels * t.cost for t in tasks)
    n = (seconds + spent) / per_spp if per_spp > 0 else 1.0
    return {t.task_id: max(n, 1e-9) for t in tasks}


def _bisect(fits, *, top: float = 1e12) -> float:
    """The largest lam in [0, top] with fits(lam) (fits is monotone: true, then false)."""
    low, high = 0.0, 1.0
    while fits(high) and high < top:
        low, high = high, high * 4
    for _ in range(80):
        mid = (low + high) / 2
        low, high = (mid, high) if fits(mid) else (low, mid)
    return low


def _first(reaches, *, top: float = 1e12) -> float:
    """The smallest lam in [0, top] with reaches(lam) (monotone: false, then true); top if none."""
    low, high = 0.0, 1.0
    while not reaches(high):
        if high >= top:
            return top
        low, high = high, high * 4
    for _ in range(80):
        mid = (low + high) / 2
        low, high = (low, mid) if reaches(mid) else (mid, high)
    return high
