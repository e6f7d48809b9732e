"""From the rule set's outputs (Rl, Ls, Ibs) and the scene's baseline to one task's render settings.

Each output is first turned into a position t in [0, 1] through its labels: the centroid of its
i-th of n terms (file order, smallest first) maps to i / (n - 1), linearly between, clamped
outside. So an output that is exactly one label gives that label's position (VS -> 0, N -> 0.5,
VB -> 1 with five labels), whatever the trapezoids' shapes. Then, with D, P the baseline's
max_depth and samples per pixel (`magarro.ontology.baseline.Baseline`, the scene's unoptimised
settings, the paper's 8 bounces and 1024 samples) and the `Latitude` the rules have:

    max_depth = round(d0 + (D - d0) * t_Rl)          d0 = min(min_depth, D); range [d0, D]
    spp       = max(1, round(P * f ** (1 - t_Ls)))   f = min_spp_fraction;   range [max(1, fP), P]
    band_px   = round(max_band_px * t_Ibs)                                   range [0, max_band_px]
    rr_depth  = min(rr_depth, max_depth)

(round = half up). Each is non-decreasing in its output, never above the scene's own setting
(the rules only ever save work), never below 1 sample or depth 1. With the defaults (min_depth 3,
min_spp_fraction 1/8, max_band_px 16) and the paper's baseline, Rl = VS gives depth 3 (camera
ray, two bounces: indirect light survives), Ls = VS 128 samples, Ibs = VS no band at all.

An unbounded baseline depth (-1) spans [d0, `unbounded_depth_as`] (16): a depth at the top of that
range keeps the scene's own -1, anything lower is that finite depth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from magarro.rules.engine import Clipped, Evaluation
from magarro.rules.rule_file import RuleSet
from magarro.ontology.baseline import Baseline

REQUIRED_OUTPUTS = ("Rl", "Ls", "Ibs")


@dataclass(frozen=True, kw_only=True)
class Latitude:
    """How far the rules may move away from the baseline."""

    min_depth: int = 3  # the depth Rl = VS gives (capped at max_depth)
    min_spp_fraction: float = 1.0 / 8.0  # the share of spp Ls = VS gives
    max_band_px: int = 16  # the band Ibs = VB gives; Ibs = VS gives none
    unbounded_depth_as: int = 16  # the top of Rl's depth range when the baseline's is -1

    def __post_init__(self):
        for name in ("min_depth", "unbounded_depth_as"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"Latitude.{name} must be an integer >= 1, got {value!r}")
        if isinstance(self.max_band_px, bool) or not isinstance(self.max_band_px, int) \
                or self.max_band_px < 0:
            raise ValueError(f"Latitude.max_band_px must be an integer >= 0, "
                             f"got {self.max_band_px!r}")
        fraction = self.min_spp_fraction
        if isinstance(fraction, bool) or not isinstance(fraction, (int, float)) \
                or not 0.0 < fraction <= 1.0:
            raise ValueError(f"Latitude.min_spp_fraction must be in (0, 1], got {fraction!r}")


LATITUDE = Latitude()


@dataclass(frozen=True, kw_only=True)
class TaskSettings:
    """What one task is rendered with, and why (the rules that fired)."""

    max_depth: int  # -1 only when the baseline's is and the rules kept it
    rr_depth: int
    spp: int
    band_px: int
    fired_rules: tuple[str, ...]  # strongest first
    defaulted: tuple[str, ...]  # outputs no rule fired (their declared default was used)
    clipped: tuple[Clipped, ...]  # inputs outside their universe, clipped
    evaluation: Evaluation


def level_position(rule_set: RuleSet, output: str, value: float) -> float:
    """Position in [0, 1] of a crisp output value among its labels (see module docstring)."""
    terms = rule_set.variable(output).terms
    anchors = [term.shape.centroid() for term in terms]
    if len(terms) == 1:
        return 1.0
    return float(np.interp(value, anchors, np.linspace(0.0, 1.0, len(terms))))


def task_settings(evaluation: Evaluation, rule_set: RuleSet, baseline: Baseline,
                  latitude: Latitude = LATITUDE) -> TaskSettings:
    """Map an evaluation of `rule_set` (which must have outputs Rl, Ls, Ibs) to render settings."""
    missing = [n for n in REQUIRED_OUTPUTS if n not in rule_set.output_names]
    if missing:
        raise ValueError(f"rule set {rule_set.name!r} lacks output(s) {', '.join(missing)} "
                         f"needed for render settings")
    t_rl, t_ls, t_ibs = (level_position(rule_set, n, evaluation.output(n)) for n in REQUIRED_OUTPUTS)
    top = latitude.unbounded_depth_as if baseline.unbounded else baseline.max_depth
    floor_depth = min(latitude.min_depth, top)
    depth = _round(floor_depth + (top - floor_depth) * t_rl)
    depth = min(max(depth, 1), top)
    rr_depth = min(baseline.rr_depth, depth)
    if baseline.unbounded and depth == top:
        depth = baseline.max_depth  # the rules kept the scene's own (unbounded) depth
    spp = _round(baseline.spp * latitude.min_spp_fraction ** (1.0 - t_ls))
    spp = min(max(spp, 1), baseline.spp)
    band = min(max(_round(latitude.max_band_px * t_ibs), 0), latitude.max_band_px)
    return TaskSettings(max_depth=depth, rr_depth=rr_depth, spp=spp,
                        band_px=band, fired_rules=evaluation.fired_rules,
                        defaulted=evaluation.defaulted, clipped=evaluation.clipped,
                        evaluation=evaluation)


def _round(x: float) -> int:
    return int(math.floor(x + 0.5))
