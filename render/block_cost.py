"""The cost of a sample per block of a task, from the importance map: the Analyst's cost maps.

The Master spreads a task's samples over its blocks by n_b ~ sqrt(v_b / c_b)
(rules/pixel_allocation). With c_b uniform within the task, the plan put its samples on pixels
that cost 1.15-1.23x the task's mean sample (bench/pixel_allocation, run 1): the blocks where
the pilot saw variance are where paths are long. The Analyst's map knows where paths are long,
so it sends each task its map pooled per block of the task's sample map (render/sample_map's
block for that rectangle), relative to the task's own mean: the Master scales it by the task's
calibrated cost (agents/sample_plan). Pure (numpy).
"""

from __future__ import annotations

import numpy as np

from magarro.ontology.rectangle import Rectangle
from magarro.ontology.rendering import CostMap

# No block is costed below 1/20 of its task's mean: a block the map's few paths saw as all
# background may hold an edge its lanes missed; at the floor its samples are still capped by
# the shape's MAX_SPREAD (rules/pixel_allocation).
MIN_RELATIVE = 0.05


def cost_map(cost: np.ndarray, rect: Rectangle) -> CostMap:
    """The map `cost` (a full-image (h, w) array of predicted seconds a pixel) pooled per block
    of `rect`'s sample map, over the task's pixel-weighted mean, floored at MIN_RELATIVE."""
    from magarro.render.sample_map import block_size, pooled

    cost = np.asarray(cost, dtype=np.float64)
    if cost.ndim != 2 or not rect.fits(cost.shape[1], cost.shape[0]):
        raise ValueError(f"rectangle {rect} lies outside the {cost.shape} cost map")
    if not np.isfinite(cost).all() or (cost < 0).any():
        raise ValueError("a cost map must be finite and >= 0")
    block = block_size(rect)
    grid, pixels = pooled(cost, rect, block)
    mean = float((grid * pixels).sum() / pixels.sum())
    relative = grid / mean if mean > 0 else np.ones_like(grid)
    relative = np.maximum(relative, MIN_RELATIVE)
    relative /= float((relative * pixels).sum() / pixels.sum())
    rows, columns = grid.shape
    return CostMap(block=block, rows=rows, columns=columns,
                   costs=tuple(float(c) for c in relative.ravel()))


def block_costs(cost: CostMap | None, seconds: float, rect: Rectangle) -> np.ndarray | float:
    """Seconds of a sample per block of `rect`: its cost map's grid times the task's `seconds`
    of one sample of one pixel, or `seconds` alone (uniform) without a map or for one that
    does not fit `rect`."""
    if cost is None or not cost.fits(rect):
        return seconds
    return np.asarray(cost.costs, dtype=np.float64).reshape(cost.rows, cost.columns) * seconds
