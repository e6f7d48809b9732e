"""Samples per block of pixels within a task (rules `samples`): the shape of a sample map. Pure.

Within a task of blocks b (p_b pixels, v_b the relative variance of one sample, c_b the cost of
one sample of one pixel), n_b samples per pixel give the task's error and cost

    E = sum_b p_b v_b / n_b        T = sum_b p_b c_b n_b

and, as between tasks (rules/sample_allocation), the least error for a cost is n_b ~ sqrt(v_b /
c_b). A map is written n_b = n * s_b: `n` the task's mean samples per pixel, `s` its *shape*
(pixel-weighted mean 1). With the shape fixed, the task is one unknown again: E = V'/n and
T = C' n with the effective figures

    V' = sum_b p_b v_b / s_b / P        C' = sum_b p_b c_b s_b / P

so the task-level allocation, fed V' and C', chooses every task's n as the one global
Lagrange multiplier would: the per-block optimum over the whole image, exactly.

A few pilot samples misjudge a block (a rare bright path it missed reads as v = 0): each v_b is
floored at `VARIANCE_FLOOR` of the task's mean and the shape kept within `MAX_SPREAD` of its
mean, so no block is starved on one estimate and none takes the task.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

VARIANCE_FLOOR = 0.05     # of the task's mean variance: no block below it
MAX_SPREAD = 8.0          # a block's samples within [mean / 8, mean * 8]
MIN_SAMPLES = 2           # per pixel of a pass: both halves need one (render/sample_sums)


@dataclass(frozen=True, eq=False)
class BlockShape:
    """A task's shape (rows, cols), pixel-weighted mean 1, and its effective figures; `block`
    the side of its blocks in pixels (0: not known here, the caller's)."""

    shape: np.ndarray
    variance: float          # V' (relative variance of one sample under the shape)
    cost: float              # C' (seconds of one sample of one pixel under the shape)
    block: int = 0


def block_shape(variance: np.ndarray, cost: np.ndarray, pixels: np.ndarray) -> BlockShape:
    """The shape sqrt(v / c), floored and bounded (module docstring), of one task's blocks."""
    v, c, p = (np.asarray(a, dtype=np.float64) for a in (variance, cost, pixels))
    if not (v.shape == c.shape == p.shape) or v.size == 0:
        raise ValueError(f"variance, cost and pixels must be one non-empty shape, got "
                         f"{v.shape}, {c.shape}, {p.shape}")
    for name, a in (("variance", v), ("cost", c), ("pixels", p)):
        if not np.isfinite(a).all() or (a < 0).any():
            raise ValueError(f"block {name} must be finite and >= 0")
    if p.sum() <= 0:
        raise ValueError("a task of no pixels")
    if (c[p > 0] <= 0).any():
        raise ValueError("every block with pixels needs a cost > 0")
    mean_v = float((p * v).sum() / p.sum())
    if mean_v <= 0:
        shape = np.where(p > 0, 1.0, 0.0)
    else:
        floored = np.maximum(v, VARIANCE_FLOOR * mean_v)
        raw = np.sqrt(floored / np.where(c > 0, c, 1.0))
        shape = _bounded(raw, p)
    total = p.sum()
    used = p > 0
    return BlockShape(shape=shape,
                      variance=float((p * v / np.where(used, shape, 1.0))[used].sum() / total),
                      cost=float((p * c * shape)[used].sum() / total))


def _bounded(raw: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """clip(a * raw, 1 / MAX_SPREAD, MAX_SPREAD) with its pixel-weighted mean 1: the mean
    grows with a (monotone), so a is found by bisection."""
    total = pixels.sum()

    def mean(a: float) -> float:
        return float((pixels * np.clip(a * raw, 1.0 / MAX_SPREAD, MAX_SPREAD)).sum() / total)

    low, high = 0.0, 1.0 / max(float((pixels * raw).sum() / total), 1e-300)
    while mean(high) < 1.0:
        low, high = high, high * 2
    for _ in range(100):
        mid = (low + high) / 2
        low, high = (mid, high) if mean(mid) < 1.0 else (low, mid)
    shape = np.clip(high * raw, 1.0 / MAX_SPREAD, MAX_SPREAD)
    return np.where(pixels > 0, shape, 0.0)


def block_counts(shape: np.ndarray, mean_spp: float) -> np.ndarray:
    """Samples per pixel of each block for a task mean of `mean_spp` (at least MIN_SAMPLES)."""
    if not (math.isfinite(mean_spp) and mean_spp > 0):
        raise ValueError(f"the mean samples must be finite and > 0, got {mean_spp}")
    return np.maximum(MIN_SAMPLES, np.rint(np.asarray(shape) * mean_spp)).astype(np.int64)
