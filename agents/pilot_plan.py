"""The whole-image pilot of rules `samples`, rendered beside the analysis. Pure.

Each agent that prepares the scene renders its stripes of rows (`pilot_stripes`), so the pilot
covers the image before the Analyst's map exists. What the Master needs per task then comes from
the image-wide figures: its variance from the pilot's sums over its rectangle (agents/sample_plan),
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


# The pilot's continuation (prepare-scene pass 1): asked of each agent as soon as its stripes
# came, so that it renders while the Master waits for the other agents' stripes and plans (the
# last pilot to the first award took 0.16-0.20 s on the loaded 2 cores, cornell 640x480, with
# the agents' stripes ending up to 0.17 s apart). 2 samples a pixel take 0.24-0.32 s an agent
# there (one thread); an even count keeps the halves (even and odd samples) balanced. Only
# where the pilot and it stay a small part of the baseline: uniform samples are worth less
# than allocated ones.
CONTINUATION_SPP = 2


def continuation_samples(baseline_spp: int, pilot_spp: int) -> int:
    """Samples per pixel of the pilot's continuation: CONTINUATION_SPP while pilot and
    continuation together stay within 1/8 of the baseline, else 0 (none)."""
    if pilot_spp < 1 or baseline_spp < 1:
        raise ValueError(f"pilot of {pilot_spp} spp for a baseline of {baseline_spp}")
    return CONTINUATION_SPP if 8 * (pilot_spp + CONTINUATION_SPP) <= baseline_spp else 0


# Rows of one stripe: agent i of n renders stripes i, i + n, ..., so every agent's share has
# the same mix of cheap and expensive rows. With one band of contiguous rows each, the agent of
# hetero's upper half finished its band 0.44-0.57 s before the other's (its band 0.71-1.10 s
# against 1.16-1.73 s, 640x480 at 2 spp, loaded machine) and waited idle. One render call for
# all of an agent's stripes (one fixed cost); their sums span the image (2x a band's bytes).
STRIPE_ROWS = 8


def pilot_stripes(index: int, parts: int, width: int, height: int) -> tuple[Rectangle, ...]:
    """Agent `index` of `parts`' stripes of rows of the image (STRIPE_ROWS rows, fewer when the
    image has too few rows for a stripe per agent; none when it has fewer rows than agents)."""
    if not 0 <= index < parts:
        raise ValueError(f"pilot share {index} of {parts}")
    if width < 1 or height < 1:
        raise ValueError(f"no pilot stripes in a {width}x{height} image")
    rows = max(1, min(STRIPE_ROWS, height // parts))
    starts = range(index * rows, height, parts * rows)
    return tuple(Rectangle(x=0, y=y, width=width, height=min(rows, height - y)) for y in starts)


def _overlap(a: Rectangle, b: Rectangle) -> int:
    w = min(a.x + a.width, b.x + b.width) - max(a.x, b.x)
    h = min(a.y + a.height, b.y + b.height) - max(a.y, b.y)
    return max(0, w) * max(0, h)


def pilot_costs(tasks: Sequence[TaskOutline],
                bands: Sequence[tuple[Sequence[Rectangle], float]], *,
                spp: int, baseline_spp: int) -> dict[str, TaskCost]:
    """Each task's share of the pilots' time: `bands` are each agent's stripes (rectangles)
    and their render seconds; a task is given the seconds its covered pixels cost by the map
    (its `cost` density; by area where the map has none), so that the map's relative costs and
    the measured seconds agree. Tasks no stripe covered are left out (they take the median
    figures). `cost` is the reference seconds of the task at the baseline's samples (for bids
    and deadlines)."""
    if not bands or spp < 1:
        return {}
    use_map = all(t.cost > 0 for t in tasks)

    def weight(t: TaskOutline, pixels: int) -> float:
        return (t.cost / t.rect.size if use_map else 1.0) * pixels

    out = {}
    for stripes, seconds in bands:
        covered = [(t, sum(_overlap(t.rect, r) for r in stripes)) for t in tasks]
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
