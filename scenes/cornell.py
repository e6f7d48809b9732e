"""The Cornell box, as Mitsuba ships it, with a size and baseline chosen by the caller."""

from __future__ import annotations

from typing import Any

from magarro.ontology.baseline import Baseline


def cornell(*, width: int = 64, height: int = 64, spp: int = 16, max_depth: int = 8,
            rr_depth: int = 5, light_scale: float = 1.0, black: bool = False) -> dict[str, Any]:
    """The Cornell box scene dict (Mitsuba's `cornell_box()`), `width` x `height` pixels.

    `light_scale` multiplies the ceiling light (stiff cases: 1e6); `black=True` switches the
    light off, so the reference is all zero. A Mitsuba variant must be selected first
    (`magarro.render.variant.select_variant`); it is selected here when none is.
    """
    _require_variant()
    import mitsuba as mi

    _check_size(width, height)
    scene = mi.cornell_box()
    film = scene["sensor"]["film"]
    film["width"], film["height"] = int(width), int(height)
    scene["sensor"]["sampler"]["sample_count"] = int(spp)
    scene["integrator"] = {"type": "path", "max_depth": int(max_depth), "rr_depth": int(rr_depth)}
    radiance = scene["light"]["emitter"]["radiance"]
    value = [0.0, 0.0, 0.0] if black else [v * light_scale for v in radiance["value"]]
    scene["light"]["emitter"]["radiance"] = {"type": "rgb", "value": value}
    return scene


def baseline_of(scene: dict[str, Any]) -> Baseline:
    """The baseline written into a scene dict built here."""
    integrator = scene["integrator"]
    return Baseline(spp=int(scene["sensor"]["sampler"]["sample_count"]),
                    max_depth=int(integrator.get("max_depth", 8)),
                    rr_depth=int(integrator.get("rr_depth", 5)))


def _check_size(width: int, height: int) -> None:
    if int(width) < 1 or int(height) < 1:
        raise ValueError(f"image size must be at least 1x1, got {width}x{height}")


def _require_variant() -> None:
    from magarro.render.variant import select_variant

    select_variant()
