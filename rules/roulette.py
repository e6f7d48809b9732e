"""Where Russian roulette starts (the default rules): the candidate with the least error x cost.

Pure (no Mitsuba). Roulette is unbiased: where it starts changes a sample's variance and its
cost, never the image's expectation, so the rules may choose it per scene. At equal time the
error of an estimator is proportional to v x c, v the relative variance of one sample and c its
cost; the candidate with the least v x c wins, but the scene's own rr_depth is left only for a
candidate better by `MARGIN` (the probe's figures are noisy and its own choice must not move
the image for nothing).

Measured (bench/roulette.py, bench/results/roulette.log; 640x480, depth 8, one thread, 64 spp
uniform over the whole image, relMSE x CPU over rr 5's, medians of 3 interleaved rounds):
hetero no roulette 0.944 (rounds 0.91-0.95; the lead's 0.913), rr 7 0.962, rr 6 0.969; cornell
no roulette 1.148, rr 3 1.001. Most of the gain is at no roulette, none of the loss is saved
between, so the candidates are the scene's own and "no roulette" (rr_depth past max_depth)
where max_depth is bounded and small enough that paths without roulette stay short
(`NO_ROULETTE_MAX_DEPTH`); an unbounded depth keeps the scene's (a path without roulette would
never end).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

# The probe's v x c of no roulette over rr 5 spread 0.90-0.96 (hetero, std 0.023, 5 seeds at
# 640x480) and 1.15-1.17 (cornell; bench/roulette.py --probe): its cost is deterministic (ray
# queries), its variance's noise is the spread. A switch needs more than one std of it; where
# the candidates are truly equal a switch by noise costs nothing.
MARGIN = 0.03
# A cold probe costs 2-4 CPU s (render/roulette), once a package and depth, beside the work that
# asked it (never waited for: the Master's _roulette); its choice gains 5-9% of the rendering
# (hetero) of every later work. A work with less time (a test, the demo) asks for none.
WAIT_MIN_S = 20.0
# A work rendered by samples (no --time: its length is not known before the pilot) asks for a
# probe when it renders at least this many pixel samples: 640x480 at 256 spp (79 M) took 24 s
# of 2 cores here (plain mi.render, hetero), so 2^26 is about WAIT_MIN_S of such a scene.
PROBE_MIN_SAMPLES = 1 << 26
# no roulette only where paths are short anyway: at depth 8 it cost 1.09x (hetero) and 1.15x
# (cornell) of rr 5; a deeper bound lets a closed box's paths run to it
NO_ROULETTE_MAX_DEPTH = 16


@dataclass(frozen=True, kw_only=True)
class RouletteFigures:
    """One candidate as the probe measured it: relative variance of one sample and its cost
    (any unit, the same for every candidate of a probe)."""

    rr_depth: int
    variance: float
    cost: float

    def __post_init__(self) -> None:
        if isinstance(self.rr_depth, bool) or not isinstance(self.rr_depth, int) \
                or self.rr_depth < 1:
            raise ValueError(f"rr_depth must be an integer >= 1, got {self.rr_depth!r}")
        for name in ("variance", "cost"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise ValueError(f"rr_depth {self.rr_depth}: {name} must be finite and >= 0, "
                                 f"got {value!r}")

    @property
    def merit(self) -> float:
        """v x c: proportional to the error at equal time (lower is better)."""
        return self.variance * self.cost


@dataclass(frozen=True, kw_only=True)
class RouletteChoice:
    rr_depth: int
    own: int                 # the scene's rr_depth
    ratio: float             # the chosen candidate's v x c over the scene's own (1: kept)
    why: str


def no_roulette(max_depth: int) -> int:
    """The rr_depth at which no path of `max_depth` vertices meets roulette."""
    return max_depth + 1


def candidates(own: int, max_depth: int) -> tuple[int, ...]:
    """The rr depths worth probing: the scene's own and, for a bounded small depth that roulette
    can reach, no roulette. A single candidate means there is nothing to probe."""
    if own < 1:
        raise ValueError(f"rr_depth must be >= 1, got {own}")
    if max_depth < 1 or max_depth > NO_ROULETTE_MAX_DEPTH or own > max_depth:
        return (own,)
    return (own, no_roulette(max_depth))


def choose(figures: Sequence[RouletteFigures], *, own: int,
           margin: float = MARGIN) -> RouletteChoice:
    """The candidate with the least v x c if it beats the scene's own (`own`, which must be
    among `figures`) by more than `margin`; the scene's own otherwise. A candidate with zero
    variance or cost cannot be judged (a probe that saw nothing) and is never chosen; nor is
    one when the scene's own figures are zero."""
    if not 0 <= margin < 1:
        raise ValueError(f"margin must lie in [0, 1), got {margin}")
    by_depth = {f.rr_depth: f for f in figures}
    if own not in by_depth:
        raise ValueError(f"the scene's rr_depth {own} is not among the candidates "
                         f"{sorted(by_depth)}")
    base = by_depth[own]
    if base.variance <= 0 or base.cost <= 0:
        return RouletteChoice(rr_depth=own, own=own, ratio=1.0,
                              why="the scene's own: the probe saw no variance or no cost")
    best, ratio = own, 1.0
    for f in figures:
        if f.rr_depth == own or f.variance <= 0 or f.cost <= 0:
            continue
        # by factors (a product of two tiny figures underflows to 0, "infinitely better")
        r = (f.variance / base.variance) * (f.cost / base.cost)
        if 0 < r < ratio:
            best, ratio = f.rr_depth, r
    if best != own and ratio < 1.0 - margin:
        return RouletteChoice(rr_depth=best, own=own, ratio=ratio,
                              why=f"error x cost {ratio:.3f} of the scene's own")
    return RouletteChoice(rr_depth=own, own=own, ratio=1.0,
                          why=f"the scene's own: no candidate better by {100 * margin:.0f}%"
                          + (f" (best {ratio:.3f})" if best != own else ""))


def worth_probing(time_budget: float | None) -> bool:
    """Whether a work of this time budget (None: none given) asks for a probe for the later
    works: WAIT_MIN_S seconds or more, or no budget (then as `probes_by_samples` says)."""
    return time_budget is None or time_budget >= WAIT_MIN_S


def probe_min_samples(time_budget: float | None) -> int:
    """The pixel samples a work must render to ask for a probe: PROBE_MIN_SAMPLES without a
    time budget (its length is its samples), none with one (the budget decided)."""
    return PROBE_MIN_SAMPLES if time_budget is None else 0


def probes_by_samples(width: int, height: int, spp: int, min_samples: int) -> bool:
    """Whether a work of width x height pixels at spp renders at least `min_samples`."""
    if width < 1 or height < 1 or spp < 1 or min_samples < 0:
        raise ValueError(f"a {width}x{height} image at {spp} spp, at least {min_samples}: "
                         "sizes and samples must be >= 1, the bound >= 0")
    return width * height * spp >= min_samples
