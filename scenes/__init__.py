"""magarro.scenes: scene builders (keyword-only functions returning Mitsuba scene dicts).

Built-in scenes are addressed by name (`BUILTINS`); each has its baseline settings: the paper's
8 bounces and 1024 samples (`baseline(name)`), and small ones for tests (`small_baseline`).
`magarro.scenes.upgrade` rewrites Mitsuba 0.x scene files for Mitsuba 3.
"""

from __future__ import annotations

from magarro.ontology.baseline import Baseline   # the rendering ontology's, used by every layer

PAPER = Baseline(spp=1024, max_depth=8)   # the paper's: 8 bounces, 1024 samples

BUILTINS = ("cornell", "hetero")

_TEST = {"cornell": Baseline(spp=16, max_depth=8), "hetero": Baseline(spp=16, max_depth=8)}


def builder(name: str):
    """The builder function of a built-in scene, by name."""
    if name == "cornell":
        from magarro.scenes.cornell import cornell
        return cornell
    if name == "hetero":
        from magarro.scenes.hetero import hetero
        return hetero
    raise KeyError(f"no built-in scene named {name!r}; built-ins: {', '.join(BUILTINS)}")


def baseline(name: str) -> Baseline:
    """The unoptimised baseline of a built-in scene (the paper's: 8 bounces, 1024 spp)."""
    builder(name)
    return PAPER


def small_baseline(name: str) -> Baseline:
    """A small baseline for tests."""
    builder(name)
    return _TEST[name]


__all__ = ["BUILTINS", "Baseline", "PAPER", "baseline", "builder", "small_baseline"]
