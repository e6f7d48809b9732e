"""A scene's unoptimised render settings: the baseline the agents must beat."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, kw_only=True)
class Baseline:
    """Samples per pixel and path depth a scene is rendered with when nothing is optimised.

    The paper's baseline is 8 bounces and 1024 samples (`PAPER`); tests use much smaller ones.
    `rr_depth` is the depth where Russian roulette starts (Mitsuba's path tracer default: 5).
    """

    spp: int
    max_depth: int
    rr_depth: int = 5

    def __post_init__(self) -> None:
        if self.spp < 1:
            raise ValueError(f"baseline spp must be >= 1, got {self.spp}")
        if self.max_depth < 1 and self.max_depth != -1:
            raise ValueError(f"baseline max_depth must be >= 1 (or -1, unbounded), got {self.max_depth}")
        if self.rr_depth < 1:
            raise ValueError(f"baseline rr_depth must be >= 1, got {self.rr_depth}")


PAPER = Baseline(spp=1024, max_depth=8)
