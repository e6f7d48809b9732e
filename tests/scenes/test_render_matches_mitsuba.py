"""At the scene's own integrator and depth, tiles rendered as the agents render them match plain
Mitsuba on the same file within noise: over 16 seeds, relMSE against a reference of 64x the
samples (1% worst pixels left out) at most 1.1x plain Mitsuba's, mean brightness within 1% (or
3 standard errors of plain's own means, for the particle tracer's noisier mean).

Both sides render a quarter of the scene's samples per seed: more seeds for the same time, so
that the ratio of the means spreads by about 4% (measured), not the 5-9% of fewer full-sample
images: 1.1 is 2.5 spreads away."""

from __future__ import annotations

import numpy as np
import pytest

from magarro.ontology.rectangle import Rectangle
from magarro.render.scene import load_scene
from tests.scenes.conftest import plain_mitsuba, scene_path, trimmed_relmse

SEEDS = tuple(range(1, 17))
SPP_DIVISOR = 4


def tiled(scene, *, spp: int, seed: int, cols: int = 2, rows: int = 1) -> np.ndarray:
    """The image as crops, each with its own seed (as tasks are), put side by side."""
    image = np.zeros((scene.height, scene.width, 3), np.float32)
    xs = np.linspace(0, scene.width, cols + 1).astype(int)
    ys = np.linspace(0, scene.height, rows + 1).astype(int)
    for j in range(rows):
        for i in range(cols):
            rect = Rectangle(int(xs[i]), int(ys[j]), int(xs[i + 1] - xs[i]), int(ys[j + 1] - ys[j]))
            image[rect.y:rect.y + rect.height, rect.x:rect.x + rect.width] = scene.render(
                rect, spp=spp, max_depth=scene.baseline.max_depth, seed=seed * 97 + j * cols + i)
    return image


def match(name: str, ours_of_seed) -> tuple[float, float, float]:
    """(relMSE ratio, |mean / reference mean - 1|, the brightness tolerance)."""
    path = scene_path(name)
    spp = max(1, load_scene(path).baseline.spp // SPP_DIVISOR)
    reference = plain_mitsuba(path, spp=64 * spp, seed=987_654_321)
    plain = [plain_mitsuba(path, spp=spp, seed=s) for s in SEEDS]
    ours = [ours_of_seed(s) for s in SEEDS]
    ratio = np.mean([trimmed_relmse(o, reference) for o in ours]) / \
        np.mean([trimmed_relmse(p, reference) for p in plain])
    brightness = abs(np.mean([o.mean() for o in ours]) / reference.mean() - 1)
    spread = np.std([p.mean() / reference.mean() for p in plain]) / np.sqrt(len(SEEDS))
    return float(ratio), float(brightness), max(0.01, 3 * float(spread))


@pytest.mark.parametrize("name", ["envmap_glass", "hidden_emitters", "search_paths",
                                  "particle_lights"])
def test_tiles__public_style_scene__match_plain_mitsuba_within_noise(name):
    scene = load_scene(scene_path(name))
    ratio, brightness, tolerance = match(
        name, lambda seed: tiled(scene, spp=max(1, scene.baseline.spp // SPP_DIVISOR), seed=seed))
    assert ratio <= 1.1, f"relMSE {ratio:.3f}x plain Mitsuba's"
    assert brightness <= tolerance, f"mean brightness off by {100 * brightness:.2f}%"
