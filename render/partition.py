"""The paper's three-level partitioning of an image into tasks, from an importance map.

Level 1: recursive division of a zone in two while its cost exceeds the maximum and both halves
keep the minimum size. Level 2: neighbouring zones of similar complexity are joined while the
union stays a rectangle and within the maximum cost. Level 3: zones are balanced to nearly equal
cost (the paper's aim of "tasks that all require roughly the same rendering time"): the image is
cut into `tasks` parts of equal cost by recursive cost-quantile bisection, so complex areas get
more, smaller tasks. It is compared with balancing level 2's zones (each gets as many tasks as
its cost holds targets, cut into equal parts, cheap neighbours joined); the one with the lower
slowest/mean ratio wins. Tasks are rectangles covering the image exactly once.

Two words, two meanings, here and in the ontology: **cost** is seconds (the importance map's
prediction at the baseline samples), **complexity** is a ratio (cost per pixel over the image's
mean, squashed to [0, 1): what the fuzzy rules read as C). The other value they read,
`neighbour_difference`, lies in [0, 1] too.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from magarro.ontology.rendering import TaskOutline
from magarro.render.importance import ImportanceMap
from magarro.ontology.rectangle import Rectangle

UNIFORM_TOLERANCE = 0.05


def squash(ratio: float) -> float:
    """A cost-per-pixel ratio over the image's mean (1 = average) squashed to [0, 1): r / (1 + r),
    so an average task has complexity 0.5 whatever the scene, and a uniform scene is all 0.5."""
    r = max(0.0, float(ratio))
    return r / (1.0 + r)


@dataclass(frozen=True, kw_only=True)
class Partition:
    """The tasks of one image at one level, with what the partitioning left out, in words."""

    level: int
    width: int
    height: int
    max_cost: float
    min_size: int
    tasks: tuple[TaskOutline, ...]
    left_out: tuple[str, ...]

    @property
    def imbalance(self) -> float:
        """Costliest task over the mean task cost (1 is perfectly balanced)."""
        values = [t.cost for t in self.tasks]
        mean = sum(values) / len(values)
        return max(values) / mean if mean > 0 else 1.0


class _Costs:
    """Sums of the cost map over rectangles in O(1) (summed-area table)."""

    def __init__(self, cost: np.ndarray) -> None:
        self.cost = cost
        self.table = np.zeros((cost.shape[0] + 1, cost.shape[1] + 1))
        self.table[1:, 1:] = cost.cumsum(0).cumsum(1)

    def sum(self, r: Rectangle) -> float:
        t = self.table
        return float(t[r.y1, r.x1] - t[r.y, r.x1] - t[r.y1, r.x] + t[r.y, r.x])

    def ratio(self, r: Rectangle) -> float:
        return self.sum(r) / r.size


def partition(importance: ImportanceMap, *, level: int = 3, tasks: int = 16, min_size: int = 8,
              max_cost: float | None = None, similarity: float = 0.25,
              balance_tolerance: float = 0.15) -> Partition:
    """Split the image of `importance` into tasks at `level` 1, 2 or 3.

    `max_cost` (seconds) defaults to the total over `tasks`; `min_size` is the smallest side a
    split may leave (a minimum larger than the image gives one task). `similarity` is how far two
    cost/size ratios may differ (relatively) to be joined at level 2.
    """
    if level not in (1, 2, 3):
        raise ValueError(f"partition level must be 1, 2 or 3, got {level}")
    if tasks < 1:
        raise ValueError(f"tasks must be >= 1, got {tasks}")
    if min_size < 1:
        raise ValueError(f"min_size must be >= 1, got {min_size}")
    if not 0 <= similarity <= 1:
        raise ValueError(f"similarity must lie in [0, 1], got {similarity}")
    costs = _Costs(importance.cost)
    height, width = importance.cost.shape
    whole = Rectangle(0, 0, width, height)
    total = costs.sum(whole)
    limit = max_cost if max_cost is not None else total / tasks
    if limit < 0:
        raise ValueError(f"max_cost must be >= 0, got {limit}")
    notes: list[str] = []
    zones = _level1(whole, costs, limit, min_size)
    if level >= 2:
        before = len(zones)
        zones = _join(zones, costs, lambda a, b, u: costs.sum(u) <= limit and _similar(costs, a, b, similarity))
        if before > len(zones):
            notes.append(f"{before - len(zones)} splits of zones with similar complexity undone (level 2)")
    if level == 3:
        candidates = [_balance(zones, costs, total / tasks, balance_tolerance, min_size),
                      _equal_parts(whole, costs, tasks, min_size)]
        zones = min(candidates, key=lambda zs: (_imbalance(zs, costs), len(zs)))
    found = _tasks(zones, costs, importance)
    return Partition(level=level, width=width, height=height, max_cost=limit, min_size=min_size,
                     tasks=found, left_out=tuple(notes + _left_out(found)))


def _imbalance(zones: list[Rectangle], costs: _Costs) -> float:
    values = [costs.sum(z) for z in zones]
    mean = sum(values) / len(values)
    return max(values) / mean if mean > 0 else 1.0


def _level1(whole: Rectangle, costs: _Costs, limit: float, min_size: int) -> list[Rectangle]:
    leaves, stack = [], [whole]
    while stack:
        zone = stack.pop()
        halves = _halves(zone, min_size) if costs.sum(zone) > limit else None
        if halves is None:
            leaves.append(zone)
        else:
            stack.extend(halves)
    return leaves


def _halves(zone: Rectangle, min_size: int, cut: int | None = None, vertical: bool | None = None):
    """Two rectangles from cutting `zone` across its longer side (or the other when too short)."""
    order = (True, False) if zone.width >= zone.height else (False, True)
    for split_x in ([vertical] if vertical is not None else order):
        length = zone.width if split_x else zone.height
        if length < 2 * min_size:
            continue
        at = min(max(cut if cut is not None else length // 2, min_size), length - min_size)
        if split_x:
            return Rectangle(zone.x, zone.y, at, zone.height), Rectangle(zone.x + at, zone.y, zone.width - at, zone.height)
        return Rectangle(zone.x, zone.y, zone.width, at), Rectangle(zone.x, zone.y + at, zone.width, zone.height - at)
    return None


def _similar(costs: _Costs, a: Rectangle, b: Rectangle, similarity: float) -> bool:
    ra, rb = costs.ratio(a), costs.ratio(b)
    top = max(ra, rb)
    return top == 0 or abs(ra - rb) / top <= similarity


def _join(zones: list[Rectangle], costs: _Costs, allowed) -> list[Rectangle]:
    """Join pairs whose union is a rectangle and `allowed`, cheapest union first, until none."""
    zones = list(zones)
    while True:
        best = None
        for i, a in enumerate(zones):
            for b in zones[i + 1:]:
                union = a.union_if_rectangle(b)
                if union is not None and allowed(a, b, union):
                    value = costs.sum(union)
                    if best is None or value < best[0]:
                        best = (value, a, b, union)
        if best is None:
            return zones
        _, a, b, union = best
        zones.remove(a)
        zones.remove(b)
        zones.append(union)


def _balance(zones: list[Rectangle], costs: _Costs, target: float, tolerance: float, min_size: int) -> list[Rectangle]:
    """Give each zone as many tasks as its cost holds targets, cut it into that many parts
    of equal cost (recursive cost-quantile bisection), then join neighbours that fit one target."""
    parts: list[Rectangle] = []
    for zone in zones:
        share = costs.sum(zone) / target if target > 0 else 0.0
        parts.extend(_equal_parts(zone, costs, max(1, int(np.ceil(share - tolerance))), min_size))
    ceiling = target * (1 + tolerance)
    return _join(parts, costs, lambda a, b, u: costs.sum(u) <= ceiling)


def _equal_parts(zone: Rectangle, costs: _Costs, count: int, min_size: int) -> list[Rectangle]:
    if count <= 1:
        return [zone]
    first = count // 2
    halves = _quantile_halves(zone, costs, first / count, min_size)
    if halves is None:
        return [zone]
    return _equal_parts(halves[0], costs, first, min_size) + _equal_parts(halves[1], costs, count - first, min_size)


def _quantile_halves(zone: Rectangle, costs: _Costs, fraction: float, min_size: int):
    """Cut `zone` where `fraction` of its cost lies before the cut, along its longer side if possible."""
    order = (True, False) if zone.width >= zone.height else (False, True)
    block = costs.cost[zone.slices]
    for split_x in order:
        profile = block.sum(axis=0 if split_x else 1)
        length = len(profile)
        if length < 2 * min_size:
            continue
        cumulative = np.cumsum(profile)
        if cumulative[-1] > 0:
            cut = int(np.argmin(np.abs(cumulative - fraction * cumulative[-1]))) + 1
        else:
            cut = round(length * fraction)
        return _halves(zone, min_size, cut=cut, vertical=split_x)
    return None


def _tasks(zones: list[Rectangle], costs: _Costs,
           importance: ImportanceMap) -> tuple[TaskOutline, ...]:
    """The zones as tasks, ids "0", "1", ... in reading order: the `task-outline` terms the
    Analyst sends. Per task: cost, predicted seconds at the baseline samples; complexity, its
    cost/size ratio over the image's mean, squashed (`squash`); neighbour_difference, the largest
    |r_i - r_j| / max(r_i, r_j) over its neighbours' ratios, 0 (same) to 1; background_only,
    every camera ray misses the scene; specular_fraction, the share of its pixels whose camera
    ray hits a mirror or glass; uniform, the cost is the same within 5% over the whole task."""
    zones = sorted(zones, key=lambda r: (r.y, r.x))
    whole = sum(costs.sum(z) for z in zones)
    mean_ratio = whole / sum(z.size for z in zones)
    ratios = [costs.ratio(z) for z in zones]
    result = []
    for i, zone in enumerate(zones):
        neighbours = tuple(j for j, other in enumerate(zones) if j != i and zone.touches(other))
        difference = 0.0
        for j in neighbours:
            top = max(ratios[i], ratios[j])
            if top > 0:
                difference = max(difference, abs(ratios[i] - ratios[j]) / top)
        block = importance.cost[zone.slices]
        low, high = float(block.min()), float(block.max())
        result.append(TaskOutline(
            task_id=str(i), rect=zone, cost=costs.sum(zone),
            complexity=squash(ratios[i] / mean_ratio if mean_ratio > 0 else 1.0),
            neighbour_difference=difference,
            background_only=bool(importance.background[zone.slices].all()),
            specular_fraction=float(importance.delta[zone.slices].mean()),
            uniform=high <= low * (1 + UNIFORM_TOLERANCE) or high == 0.0,
        ))
    return tuple(result)


def _left_out(tasks: tuple[TaskOutline, ...]) -> list[str]:
    notes = []
    background = [t.task_id for t in tasks if t.background_only]
    if background:
        notes.append(f"{len(background)} background-only tasks need 1 bounce and few samples: "
                     f"{', '.join(background)}")
    plain = [t.task_id for t in tasks if t.specular_fraction == 0 and not t.background_only]
    if plain and len(plain) + len(background) == len(tasks):
        # Only when nothing in view is a mirror or glass: a diffuse task's light may still come
        # through glass elsewhere (caustics), and cutting its depth would darken it.
        notes.append("no task sees a mirror or glass: no depth beyond diffuse bounces needed")
    calm = [t.task_id for t in tasks if t.neighbour_difference < 0.1]
    if calm:
        notes.append(f"{len(calm)} tasks agree with all neighbours (difference < 0.1): band can be "
                     f"0: {', '.join(calm)}")
    return notes
