"""The cost of a sample per block of a task, from the importance map: the Analyst's cost maps.

The Master spreads a task's samples over its blocks by n_b ~ sqrt(v_b / c_b)
(rules/pixel_allocation). With c_b uniform within the task, the plan put its samples on pixels
that cost 1.15-1.23x the task's mean sample (bench/pixel_allocation, run 1): the blocks where
the pilot saw variance are where paths are long. The Analyst's map knows where paths are long,
so it sends each task its map pooled per block of the task's sample map (render/sample_map's
block for that rectangle), in percent of the task's own mean, coarser when the analysis would
not fit its message: the Master scales it by the task's calibrated cost (agents/sample_plan).
Pure (numpy).
"""

from __future__ import annotations

from typing import Callable

import msgspec
import numpy as np

from magarro.ontology.rectangle import Rectangle
from magarro.ontology.rendering import CostMap, TaskOutline

# No block is costed below 1/20 of its task's mean: a block the map's few paths saw as all
# background may hold an edge its lanes missed; at the floor its samples are still capped by
# the shape's MAX_SPREAD (rules/pixel_allocation).
MIN_RELATIVE = 0.05
# The map's spread overstates the cost's: a plan on the map itself spent 0.93-0.94x the cost it
# predicted (bench/pixel_allocation run 3, hetero and cornell 640x480: the map's dear blocks
# are dearer in the map than in the kernel), so a map's cost is its ratio to the task's
# mean to this power (sqrt: the shapes that run took, sqrt(v / map^0.5), now costed so).
MAP_COST_EXPONENT = 0.5
MAX_COARSEN = 8           # blocks of 64 px: coarser than that, the task's mean is as good


def cost_map(cost: np.ndarray, rect: Rectangle, *, coarsen: int = 1) -> CostMap:
    """The map `cost` (a full-image (h, w) array of predicted seconds a pixel) pooled per block
    of `rect`'s sample map (`coarsen` of them a side: a coarser map to send), its ratio to the
    task's pixel-weighted mean floored at MIN_RELATIVE and raised to MAP_COST_EXPONENT, in
    percent of its own mean."""
    from magarro.render.sample_map import block_size, pooled

    cost = np.asarray(cost, dtype=np.float64)
    if cost.ndim != 2 or not rect.fits(cost.shape[1], cost.shape[0]):
        raise ValueError(f"rectangle {rect} lies outside the {cost.shape} cost map")
    if not np.isfinite(cost).all() or (cost < 0).any():
        raise ValueError("a cost map must be finite and >= 0")
    if coarsen < 1:
        raise ValueError(f"a cost map coarsens by a factor >= 1, got {coarsen}")
    block = block_size(rect) * coarsen
    grid, pixels = pooled(cost, rect, block)
    mean = float((grid * pixels).sum() / pixels.sum())
    relative = grid / mean if mean > 0 else np.ones_like(grid)
    relative = np.maximum(relative, MIN_RELATIVE) ** MAP_COST_EXPONENT
    relative /= float((relative * pixels).sum() / pixels.sum())
    rows, columns = grid.shape
    return CostMap(block=block, rows=rows, columns=columns,
                   costs=tuple(int(c) for c in np.clip(np.rint(100 * relative), 1, 1_000_000)
                               .ravel()))


def block_costs(cost: CostMap | None, seconds: float, rect: Rectangle) -> np.ndarray | float:
    """Seconds of a sample per block of `rect`'s sample map: its cost map (each of its blocks
    over the sample map's blocks it covers) times the task's `seconds` of one sample of one
    pixel, or `seconds` alone (uniform) without a map or for one that does not fit `rect`."""
    from magarro.render.sample_map import block_size, grid

    block = block_size(rect)
    if cost is None or not cost.fits(rect) or cost.block % block:
        return seconds
    k = cost.block // block
    rows, columns = grid(rect, block)
    coarse = np.asarray(cost.costs, dtype=np.float64).reshape(cost.rows, cost.columns)
    return coarse[np.ix_(np.arange(rows) // k, np.arange(columns) // k)] * (seconds / 100)


def with_cost_maps(tasks: tuple[TaskOutline, ...], cost: np.ndarray,
                   fits: Callable[[tuple[TaskOutline, ...]], bool]) -> tuple[TaskOutline, ...]:
    """`tasks` each with its cost map, coarsened by 2, 4, ... (MAX_COARSEN at most) until
    `fits` accepts them (the message that carries them has a size limit), else as they were."""
    coarsen = 1
    while coarsen <= MAX_COARSEN:
        mapped = tuple(msgspec.structs.replace(t, cost_map=cost_map(cost, t.rect, coarsen=coarsen))
                       for t in tasks)
        if fits(mapped):
            return mapped
        coarsen *= 2
    return tasks
