"""The whole-image pilot of rules `samples`, rendered beside the analysis. Pure.

Each agent that prepares the scene renders one band of rows (`pilot_rows`), so the pilot covers
the image before the Analyst's map exists. What the Master needs per task then comes from the
image-wide figures: its variance from the pilot's sums over its rectangle (agents/sample_plan),
its cost from the map's cost density calibrated by the pilots' time (`pilot_costs` gives each
task its map share of that time, which is what `sample_plan.task_figures` calibrates with).
"""

from __future__ import annotations

from typing import Sequence

from magarro.agents.bidding import profile_spp
from magarro.ontology.rendering import Rectangle, TaskCost, TaskOutline


def pilot_samples(baseline_spp: int) -> int:
    """Samples per pixel of a work's pilot: about 2% of the baseline (`profile_spp`), at least 2
    (its error is read from its two halves), at most the baseline."""
    return min(baseline_spp, max(2, profile_spp(baseline_spp)))


def pilot_rows(index: int, parts: int, width: int, height: int) -> Rectangle:
    """Band `index` of `parts` equal bands of rows (the last ones take the remainder)."""
    if not 0 <= index < parts:
        raise ValueError(f"pilot band {index} of {parts}")
    parts = min(parts, height)
    index = min(index, parts - 1)
    y0, y1 = height * index // parts, height * (index + 1) // parts
    return Rectangle(x=0, y=y0, width=width, height=y1 - y0)


def _overlap(a: Rectangle, b: Rectangle) -> int:
    w = min(a.x + a.width, b.x + b.width) - max(a.x, b.x)
    h = min(a.y + a.height, b.y + b.height) - max(a.y, b.y)
    return max(0, w) * max(0, h)


def pilot_costs(tasks: Sequence[TaskOutline], bands: Sequence[tuple[Rectangle, float]], *,
                spp: int, baseline_spp: int) -> dict[str, TaskCost]:
    """Each task's share of the pilots' time: `bands` are the rows rendered and their render
    seconds; a task is given the seconds its covered pixels cost by the map (its `cost` density;
    by area where the map has none), so that the map's relative costs and the measured seconds
    agree. Tasks no band covered are left out (they take the median figures). `cost` is the
    reference seconds of the task at the baseline's samples (for bids and deadlines)."""
    if not bands or spp < 1:
        return {}
    use_map = all(t.cost > 0 for t in tasks)

    def weight(t: TaskOutline, pixels: int) -> float:
        return (t.cost / t.rect.size if use_map else 1.0) * pixels

    out = {}
    for band, seconds in bands:
        covered = [(t, _overlap(t.rect, band)) for t in tasks]
        total = sum(weight(t, px) for t, px in covered if px)
        if total <= 0 or seconds <= 0:
            continue
        for t, px in covered:
            if px:
                share = seconds * weight(t, px) / total
                prior = out.get(t.task_id, 0.0)
                out[t.task_id] = prior + share
    costs = {}
    for t in tasks:
        seconds = out.get(t.task_id)
        if seconds:
            costs[t.task_id] = TaskCost(task_id=t.task_id,
                                        cost=min(1e7, seconds * baseline_spp / spp),
                                        profile_seconds=seconds, profile_spp=spp)
    return costs
