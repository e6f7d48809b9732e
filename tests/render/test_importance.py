"""The timed importance map of the heterogeneous scene (real Mitsuba, tiny image)."""

import numpy as np
import pytest

from magarro.render.importance import importance_map
from magarro.ontology.rectangle import Rectangle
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
    assert imap.predicted_seconds(Rectangle(0, 0, 48, 36)) > imap.predicted_seconds(Rectangle(0, 0, 12, 12))


def test_importance_map__bad_spp__value_error(hetero_map):
    scene, _ = hetero_map
    with pytest.raises(ValueError):
        importance_map(scene, spp=-1)


def test_analysis_map__depth_65__traces_what_depth_8_traces():
    # the Analyst's pass is capped in depth and fixed in size: a 65-bounce baseline launches the
    # kernels an 8-bounce one does (one per bounce; uncapped, its cost grew with the depth to
    # about twice the render at 65). Counted, not timed: this machine's load moves timings 2x.
    from magarro.render.importance import analysis_map
    from magarro.render.pixel_kernel import count_kernels, kernel_history_on
    from magarro.render.scene import load_scene
    from magarro.scenes import Baseline

    kernel_history_on()
    launched = {}
    for depth in (8, 65):
        scene = load_scene("hetero", width=64, height=48, baseline=Baseline(spp=16, max_depth=depth))
        count_kernels()
        imap = analysis_map(scene)
        launched[depth] = count_kernels().launched
        assert imap.cost.shape == (48, 64) and (imap.cost >= 0).all()
    assert launched[65] == launched[8] <= 8 + 4, launched
