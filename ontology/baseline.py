"""A scene's unoptimised render settings: the baseline the agents must beat.

One struct from the scene file to the fuzzy rules: the scene loader makes it, the Analyst sends it
in its `analysis`, the Master applies the user's `--spp` / `--max-depth` once (`overridden`) and
sends the result in the `work-announcement` and every `render-task`, and the rules
(`magarro.rules.render_settings`) read it as it is, -1 (unbounded depth) included. It is the
`baseline` term of the `magarro-rendering` ontology (its ranges checked on decode); the render
core, the scenes and the rules import it from here, the shared model below them.
"""

from __future__ import annotations

from typing import Annotated

import msgspec
from msgspec import Meta

from magarro.ontology.language import Term

UNBOUNDED = -1   # Mitsuba's max_depth for "no limit"


class Baseline(Term, tag="baseline", frozen=True, kw_only=True):
    """Samples per pixel and path depth a scene is rendered with when nothing is optimised.

    The paper's baseline is 8 bounces and 1024 samples (`magarro.scenes.PAPER`); tests use much
    smaller ones.
    `max_depth` is Mitsuba's: -1 is unbounded. `rr_depth` is the depth where Russian roulette
    starts (Mitsuba's path tracer default: 5).
    """

    spp: Annotated[int, Meta(ge=1, le=1 << 20)]
    max_depth: Annotated[int, Meta(ge=-1, le=1024)]
    rr_depth: Annotated[int, Meta(ge=1, le=1024)] = 5

    def __post_init__(self) -> None:
        # msgspec checks the Meta ranges only when decoding; a struct built in Python is checked
        # here (and a ValueError raised here becomes a validation error on decode).
        for name in ("spp", "max_depth", "rr_depth"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int):
                raise ValueError(f"baseline {name} must be an integer, got {value!r}")
        if self.spp < 1:
            raise ValueError(f"baseline spp must be >= 1, got {self.spp}")
        if self.max_depth < 1 and self.max_depth != UNBOUNDED:
            raise ValueError(f"baseline max_depth must be >= 1 (or -1, unbounded), got {self.max_depth}")
        if self.rr_depth < 1:
            raise ValueError(f"baseline rr_depth must be >= 1, got {self.rr_depth}")

    @property
    def unbounded(self) -> bool:
        return self.max_depth == UNBOUNDED

    def overridden(self, *, spp: int | None = None, max_depth: int | None = None,
                   rr_depth: int | None = None) -> Baseline:
        """This baseline with the user's overrides, or the rules' roulette (None keeps the
        scene's own)."""
        if spp is None and max_depth is None and rr_depth is None:
            return self
        return msgspec.structs.replace(self, spp=self.spp if spp is None else spp,
                                       max_depth=self.max_depth if max_depth is None else max_depth,
                                       rr_depth=self.rr_depth if rr_depth is None else rr_depth)
