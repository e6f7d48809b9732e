"""Adaptation of a render agent's relative computational power V_cp (paper, "Adaptation").

A render agent turns a task's cost into a time estimate with its V_cp: `T_est = cost / V_cp`,
where `cost` is the task's profiled cost in reference seconds (the time a V_cp = 1 machine would
take). After each task it compares T_est with the real time T and adapts V_cp.

The paper's update is `V_cp <- (1 - k) V_cp + k (T - T_est)`. It is unsound:

- it adds a ratio (V_cp has no unit) to a difference of seconds, so its result depends on the
  unit of time and on the task's length (a 100 s task moves V_cp 100 times further than a 1 s
  task with the same relative error);
- its sign is backwards: an agent slower than it thought (T > T_est) gets a *larger* V_cp, so
  its next estimate is even shorter and the error grows;
- nothing keeps it positive: one task finished 10 s early gives `0.9 V_cp - 1`, negative for any
  V_cp below 1.1, and a negative power gives negative time estimates (and then swings wildly).

The intent (an exponential smoothing of the agent's power, k = 0.1, small k for smooth
adaptation) is kept in log space. With `T_est = cost / V_cp` and `T = cost / V_true`, the ratio
`T_est / T` is `V_true / V_cp`, so one task observes `ln V_true = ln V_cp + ln(T_est / T)`, and

    ln V_cp <- (1 - k) ln V_cp + k ln V_true  =  ln V_cp + k ln(T_est / T)
    V_cp    <- V_cp * exp(k * clip(ln(T_est / T), -ln 4, +ln 4))

This has no unit, keeps V_cp positive and finite, treats 100x too slow and 100x too fast alike
(symmetric in log space), and converges geometrically (factor 1 - k per task) to the true power
when the errors are multiplicative noise around it. The clip bounds what one outlier (a task
stalled by a swapping machine, a cache that made one task free) can do: at most a factor
4^k = 1.149 per task; a persistent 100x error is still corrected, in about 55 tasks (to 5%).
V_cp is also clamped to [1e-6, 1e6]: finite whatever a caller feeds it.

All functions are pure; bad input raises `AdaptationError` (a ValueError) naming the value.
"""

from __future__ import annotations

import math

# The paper's smoothing constant ("k is set to 0.1 in the experiments").
K = 0.1
# Largest log-ratio one task may contribute: a task 4x off counts as 4x off, 100x off as 4x.
CLIP = math.log(4.0)
# V_cp is kept within these bounds (a million times slower or faster than the reference), so that
# a caller that keeps feeding one-sided errors (a fixed T_est) never reaches 0 or overflows.
VCP_MIN = 1e-6
VCP_MAX = 1e6
# The power of the reference machine: cost is measured in its seconds.
REFERENCE_VCP = 1.0


class AdaptationError(ValueError):
    """A V_cp, time or constant that the update cannot use."""


def _positive_finite(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise AdaptationError(f"{name} must be a number, not {type(value).__name__}")
    value = float(value)
    if not math.isfinite(value):
        raise AdaptationError(f"{name} must be finite, got {value!r}")
    if value <= 0.0:
        raise AdaptationError(f"{name} must be positive, got {value!r}")
    return value


def update_vcp(vcp: float, *, t_est: float, t_real: float, k: float = K,
               clip: float = CLIP) -> float:
    """The adapted V_cp after a task estimated at `t_est` seconds took `t_real` seconds."""
    vcp = _positive_finite("V_cp", vcp)
    t_est = _positive_finite("T_est", t_est)
    t_real = _positive_finite("T_real", t_real)
    k = _positive_finite("k", k)
    if k > 1.0:
        raise AdaptationError(f"k must lie in (0, 1], got {k!r}")
    clip = _positive_finite("clip", clip)
    step = max(-clip, min(clip, math.log(t_est) - math.log(t_real)))
    return min(VCP_MAX, max(VCP_MIN, vcp * math.exp(k * step)))


def estimate_seconds(cost: float, vcp: float) -> float:
    """The time this agent expects for a task of `cost` reference seconds."""
    return _positive_finite("cost", cost) / _positive_finite("V_cp", vcp)


def cost_from_profile(profile_seconds: float, fraction: float, vcp: float) -> float:
    """A task's cost in reference seconds from a profiling render on this agent.

    The profile traced `fraction` of the final rays in `profile_seconds` on a machine of power
    `vcp`; the full task is assumed to scale linearly with the rays (each render call has a fixed
    cost of about 4 ms, docs/measured-facts.md#mitsuba-391-and-drjit-150, which the caller may
    subtract first).
    """
    fraction = _positive_finite("fraction", fraction)
    if fraction > 1.0:
        raise AdaptationError(f"fraction must lie in (0, 1], got {fraction!r}")
    return _positive_finite("profile time", profile_seconds) / fraction * _positive_finite(
        "V_cp", vcp)


def vcp_from_benchmark(seconds: float, reference_seconds: float) -> float:
    """The initial V_cp: how much faster than the reference machine this one ran the benchmark."""
    return _positive_finite("reference time", reference_seconds) / _positive_finite(
        "benchmark time", seconds) * REFERENCE_VCP
