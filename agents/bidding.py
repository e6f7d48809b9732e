"""A render agent's auction and profiling policy, as pure functions (no SPADE, no Mitsuba).

- `decide_bid(cfp, ...)`: answer to one `call-for-bids`: refuse (busy, scene not loaded, no
  task) or a `bid` with up to `MAX_CHOICES` tasks, most complex first (the paper: idle agents bid
  for the most complex open tasks), each with this agent's own T_est = cost / V_cp.
- `task_cost(...)`: which cost (reference seconds) the agent believes for a task: its own profile
  first, then the Blackboard's estimate carried by the cfp, then the Analyst's prediction.
- `profile_spp(...)`, `profiled_cost(...)`: profiling with about 2% of the baseline samples, and
  the task's cost from it, with the fixed cost of one render call kept out of the scaling.

Costs are in reference seconds: what a V_cp = 1 agent (magarro.agents.benchmark) would take at
the baseline settings.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from magarro.agents.adaptation import AdaptationError, cost_from_profile, estimate_seconds
from magarro.ontology.rendering import Bid, BidChoice, CallForBids, OpenTask

MAX_CHOICES = 3
# The paper profiles with about 5% of the final rays; here 2%: 1.6% of the samples predicted
# tile cost with log-correlation 0.993 (docs/measured-facts.md#mitsuba-391-and-drjit-150), and
# the profile is the pilot pass (render/pilot.py), whose samples are kept in the image.
PROFILE_FRACTION = 0.02
# Each render call costs a few ms whatever its samples (about 4 ms, docs/measured-facts.md):
# that part does not scale with the samples, so it is not divided by the profiled fraction.
CALL_OVERHEAD_S = 0.004


# Why an agent does not bid (the refuse's reason, a short line).
BUSY = "busy: rendering a task or holding an unanswered proposal"
NOT_LOADED = "scene not loaded: this agent has not profiled the work"
NO_TASK = "no open task in the call for bids"


@dataclass(frozen=True, kw_only=True, slots=True)
class BidDecision:
    """Either `bid` (propose) or `refusal` (refuse), never both."""

    bid: Bid | None = None
    refusal: str | None = None


def task_cost(task: OpenTask, *, own_costs: Mapping[str, float],
              analyst_costs: Mapping[str, float]) -> float | None:
    """The task's cost in reference seconds as this agent knows it; None when nobody measured
    or predicted it (a cost must be a positive finite number to count)."""
    for cost in (own_costs.get(task.task_id), task.t_est, analyst_costs.get(task.task_id)):
        if cost is not None and math.isfinite(cost) and cost > 0:
            return float(cost)
    return None


def decide_bid(cfp: CallForBids, *, busy: bool, loaded_works: frozenset[str] | set[str],
               vcp: float, own_costs: Mapping[str, float] | None = None,
               analyst_costs: Mapping[str, float] | None = None,
               max_choices: int = MAX_CHOICES) -> BidDecision:
    """The answer to `cfp` of an agent of power `vcp` (see module docstring)."""
    if busy:
        return BidDecision(refusal=BUSY)
    if cfp.work_id not in loaded_works:
        return BidDecision(refusal=NOT_LOADED)
    if not cfp.tasks or max_choices < 1:
        return BidDecision(refusal=NO_TASK)
    own, analyst = own_costs or {}, analyst_costs or {}
    ranked = sorted(cfp.tasks, key=lambda t: (-t.complexity, t.task_id))[:max_choices]
    choices = []
    for task in ranked:
        cost = task_cost(task, own_costs=own, analyst_costs=analyst)
        choices.append(BidChoice(task_id=task.task_id,
                                 t_est=_estimate(cost, vcp) if cost is not None else None))
    return BidDecision(bid=Bid(work_id=cfp.work_id, choices=tuple(choices)))


def _estimate(cost: float, vcp: float) -> float | None:
    try:
        seconds = estimate_seconds(cost, vcp)
    except AdaptationError:
        return None
    return min(seconds, 1e7)  # the ontology's bound on seconds


def profile_spp(baseline_spp: int, fraction: float = PROFILE_FRACTION) -> int:
    """Samples per pixel of a profiling render: `fraction` of the baseline, at least 1."""
    if baseline_spp < 1:
        raise ValueError(f"baseline spp must be >= 1, got {baseline_spp}")
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"profile fraction must lie in (0, 1], got {fraction}")
    return max(1, min(baseline_spp, round(baseline_spp * fraction)))


def profiled_cost(seconds: float, *, spp: int, baseline_spp: int, vcp: float,
                  overhead: float = CALL_OVERHEAD_S) -> float:
    """The task's cost in reference seconds from a profiling render of `spp` samples per pixel
    that took `seconds` on this agent (power `vcp`): t_full = a + (t - a) / f with
    f = spp / baseline_spp and a the fixed call cost (at most half the measured time)."""
    if spp < 1 or baseline_spp < spp:
        raise ValueError(f"profile spp {spp} must lie in [1, baseline spp {baseline_spp}]")
    fraction = spp / baseline_spp
    fixed = min(max(overhead, 0.0), seconds / 2) if seconds > 0 else 0.0
    # cost_from_profile scales by 1/f: feed it the part that scales plus f times the fixed part.
    return cost_from_profile(seconds - fixed * (1.0 - fraction), fraction, vcp)
