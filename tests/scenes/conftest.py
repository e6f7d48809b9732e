"""The public-style scene suite (tests/scenes/data): scenes written here in the shapes users bring
from Mitsuba's own test data and Bitterli's set, small enough to render in a fraction of a second.

| folder            | what it exercises                                                  |
|-------------------|--------------------------------------------------------------------|
| envmap_glass      | an EXR environment map, a medium inside glass, max_depth -1         |
| particle_lights   | the particle tracer (splats to the film); spot, point, area lights |
| hidden_emitters   | a non-default integrator parameter: hide_emitters                  |
| search_paths      | `<path>`, nested `<include>`s, a `$param` default naming a texture |
| old_0_5           | a Mitsuba 0.5 scene (`<lookAt>`, camelCase): `magarro upgrade`     |
| staircase         | max_depth 65, a closed room lit through a window                   |
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).parent / "data"


def scene_path(name: str) -> Path:
    return DATA / name / "scene.xml"


@pytest.fixture(autouse=True)
def _cache_in_tmp(tmp_path, monkeypatch):
    monkeypatch.setenv("MAGARRO_CACHE_DIR", str(tmp_path / "cache"))


def plain_mitsuba(path: Path, *, spp: int, seed: int, integrator: dict | None = None) -> np.ndarray:
    """The image plain Mitsuba renders of the file: `mi.load_file` and `mi.render` (with
    `integrator`, a Mitsuba dict, instead of the scene's own when given)."""
    import mitsuba as mi

    from magarro.render.image_io import drjit_threads_at_least
    from magarro.render.variant import select_variant

    select_variant(None)
    with drjit_threads_at_least(2):
        scene = mi.load_file(str(path))
    chosen = mi.load_dict(integrator) if integrator else None
    return np.array(mi.render(scene, spp=spp, seed=seed, integrator=chosen),
                    dtype=np.float32)[..., :3]


def trimmed_relmse(image: np.ndarray, reference: np.ndarray, *, trim: float = 0.01) -> float:
    """relMSE with the worst `trim` of the pixels left out (fireflies decide nothing)."""
    per_pixel = ((image - reference) ** 2 / (reference ** 2 + 1e-2)).mean(axis=-1).ravel()
    keep = np.sort(per_pixel)[: int(round(per_pixel.size * (1 - trim)))]
    return float(keep.mean())
