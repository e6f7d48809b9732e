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
Lagrange multiplier would: the per-block optimum over the whole image, exactly. A predicted c
is trusted less for the shape than for its cost: the shape is sqrt(v / c^SHAPE_COST_WEIGHT),
C' is taken on all of c (the plan's cost stays right).

A few pilot samples misjudge a block (a rare bright path it missed reads as v = 0): each v_b is
floored at `VARIANCE_FLOOR` of the task's mean and the shape kept within `MAX_SPREAD` of its
mean, so no block is starved on one estimate and none takes the task.

A block's count is rounded to whole SIMD packets (`PACKET_SAMPLES`, by error diffusion, so the
task's total stays what was planned): the pixel kernel runs a pixel's samples in consecutive
lanes, half of them even then half odd, and a pass whose every pixel has 32 or 64 samples is
its cheapest (bench/block_costs.py --parts kernel, cornell 640x480, 1 thread, medians of 3:
436-439 ns of CPU a sample; 497-518 at 33, 16 or 24; 456 at 48). A map of varied counts is
dearer whole packets or not (a random block map of mean 48: 471 ns by single samples, 477 by
packets), so what packets save is small: at 256 a pixel the map by packets took 2.4% / 3.3%
less CPU than by single samples, at the same error (bench/pixel_allocation run 2, one render
each: within the run's noise).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

VARIANCE_FLOOR = 0.05     # of the task's mean variance: no block below it
MAX_SPREAD = 8.0          # a block's samples within [mean / 8, mean * 8]
MIN_SAMPLES = 2           # per pixel of a pass: both halves need one (render/sample_sums)
# The shape of the Master's maps: sqrt(v / c^w). With c the Analyst's map as it is (Spearman
# 0.89 / 0.91 with the true cost of a block, hetero / cornell), w 0.5 lost least
# (bench/block_costs); the Analyst's cost maps now carry the map's ratio^0.5
# (render/block_cost.MAP_COST_EXPONENT), whose cost is what the shape pays, so w is 1.
SHAPE_COST_WEIGHT = 1.0
PACKET_SAMPLES = 32       # two halves of a 16-lane (AVX-512; two of AVX2's 8) packet
PACKET_MEAN = 64          # a task mean from which counts go by whole packets: below it the
                          # rounding (+-16 of at most 64) would move more error than it saves


@dataclass(frozen=True, eq=False)
class BlockShape:
    """A task's shape (rows, cols), pixel-weighted mean 1, and its effective figures; `block`
    the side of its blocks in pixels (0: not known here, the caller's)."""

    shape: np.ndarray
    variance: float          # V' (relative variance of one sample under the shape)
    cost: float              # C' (seconds of one sample of one pixel under the shape)
    block: int = 0


def block_shape(variance: np.ndarray, cost: np.ndarray, pixels: np.ndarray, *,
                cost_weight: float = 1.0) -> BlockShape:
    """The shape sqrt(v / c^cost_weight), floored and bounded (module docstring), of one
    task's blocks; its figures V' and C' with the whole of c (`cost_weight` < 1 trusts a
    predicted c less for where the samples go than for what they cost)."""
    if not 0.0 <= cost_weight <= 1.0:
        raise ValueError(f"the cost weight must lie in [0, 1], got {cost_weight}")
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
        # both as ratios to their means (the shape is scale-free): a variance of 5e-324 over a
        # cost of 2 underflowed to a raw shape of 0, whose mean no factor could make 1
        floored = np.maximum(v, VARIANCE_FLOOR * mean_v) / mean_v
        mean_c = float((p * c).sum() / p.sum())
        raw = np.sqrt(floored / (np.where(c > 0, c, mean_c) / mean_c) ** cost_weight)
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


def block_counts(shape: np.ndarray, mean_spp: float, *,
                 packet: int = PACKET_SAMPLES) -> np.ndarray:
    """Samples per pixel of each block for a task mean of `mean_spp` (at least MIN_SAMPLES):
    from a mean of PACKET_MEAN, whole multiples of PACKET_SAMPLES (at least one), the rounding
    error carried from block to block in reading order, so the task's total stays the plan's
    within a packet a pixel and no block's count is more than 1.5 packets from its own.
    `packet` 1: each block's own count rounded (what the map did before)."""
    if not (math.isfinite(mean_spp) and mean_spp > 0):
        raise ValueError(f"the mean samples must be finite and > 0, got {mean_spp}")
    target = np.asarray(shape, dtype=np.float64) * mean_spp
    if packet < 1:
        raise ValueError(f"a packet of samples must be >= 1, got {packet}")
    if packet == 1 or mean_spp < PACKET_MEAN:
        return np.maximum(MIN_SAMPLES, np.rint(target)).astype(np.int64)
    counts = np.empty(target.size, dtype=np.int64)
    carry = 0.0
    for i, want in enumerate(target.ravel()):
        n = max(1, round((want + carry) / packet)) * packet
        carry = float(np.clip(want + carry - n, -packet, packet))
        counts[i] = n
    return counts.reshape(target.shape)
