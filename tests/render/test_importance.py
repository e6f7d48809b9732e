"""The timed importance map of the heterogeneous scene (real Mitsuba, tiny image)."""

import numpy as np
import pytest

from magarro.render.importance import importance_map
from magarro.render.rect import Rect
from magarro.render.scene import load_scene
from magarro.scenes import Baseline


@pytest.fixture(scope="module")
def hetero_map():
    scene = load_scene("hetero", width=48, height=36, baseline=Baseline(spp=64, max_depth=8))
    return scene, importance_map(scene, block=12, spp=8)


def test_importance_map__hetero__sky_cheaper_than_the_stage(hetero_map):
    # top row of blocks sees only sky: one missed ray per sample
    _, imap = hetero_map
    sky = imap.cost[:12].mean()
    stage = imap.cost[12:].mean()
    assert sky < stage
    assert imap.background[:4].mean() > 0.9 and imap.delta.any()


def test_importance_map__values__finite_positive_and_grey_image(hetero_map):
    scene, imap = hetero_map
    assert imap.cost.shape == (36, 48) and np.all(np.isfinite(imap.cost)) and imap.cost.min() > 0
    grey = imap.grey()
    assert grey.dtype == np.uint8 and grey.max() == 255
    assert imap.predicted_seconds(Rect(0, 0, 48, 36)) > imap.predicted_seconds(Rect(0, 0, 12, 12))


def test_importance_map__bad_spp__value_error(hetero_map):
    scene, _ = hetero_map
    with pytest.raises(ValueError):
        importance_map(scene, spp=-1)
