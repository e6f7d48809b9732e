"""The Master's combination of passes: pilot, each task's passes (sample maps, top-up passes),
one scalar each, so the weight per unit area is the same everywhere. Real renders, small."""

import numpy as np
import pytest

from magarro.agents.master_composition import PassFigures, compose_sums, pass_scales
from magarro.ontology.rendering import BlobRef, SampleMap, TileResult, TileSpec
from magarro.ontology.rectangle import Rectangle
from magarro.render.sample_map import expand
from magarro.render.sample_sums import W, SumsAccumulator, resolve
from magarro.render.scene import load_scene
from magarro.scenes import Baseline

WIDTH, HEIGHT = 32, 24
SHA = "b" * 64
LEFT, RIGHT = Rectangle(0, 0, 16, HEIGHT), Rectangle(16, 0, 16, HEIGHT)


@pytest.fixture(scope="module")
def cornell():
    return load_scene("cornell", width=WIDTH, height=HEIGHT, baseline=Baseline(spp=16, max_depth=6))


def _pass(scene, task_id, rect, spp, seed, *, weight=1.0, sample_map=None, index=0,
          with_density=True):
    counts = None
    if sample_map is not None:
        grid = np.array(sample_map.counts).reshape(sample_map.rows, sample_map.columns)
        counts = expand(grid, rect, sample_map.block)
    sums = scene.render_sums([rect], spp=spp, seed=seed, max_depth=6, rr_depth=5, weight=weight,
                             counts=counts)
    spec = TileSpec(scene_sha256=SHA, image_width=WIDTH, image_height=HEIGHT,
                    rect=rect, spp=spp, max_depth=6, seed=seed,
                    variant="llvm_ad_rgb", sample_weight=weight, sample_map=sample_map)
    tile = TileResult(work_id="w", task_id=task_id, spec=spec,
                      tile=BlobRef(url="http://localhost/blobs/" + SHA, sha256=SHA, size=1),
                      region=sums.region, t_real=0.1, pass_index=index,
                      density=sums.density if with_density else None, samples=sums.samples)
    return tile, sums.data


def _pilot(scene, rects, spp=4):
    pilot = SumsAccumulator(WIDTH, HEIGHT)
    for i, r in enumerate(rects):
        sums = scene.render_sums([r], spp=spp, seed=900 + i, max_depth=6, rr_depth=5)
        pilot.add(sums.region, sums.data)
    return pilot


def _flat(data):
    columns = data[4:-4, :, W].mean(axis=0)[4:-4]     # per column, off the border
    return np.abs(columns / columns.mean() - 1).max(), columns


def _passes(scene, with_density=True):
    # left: one pass with a 10:1 map (blocks of 8: 4 samples in its left column, 40 in its
    # right), asked at K/spp as the Master does; right: a first pass of 12 spp and a top-up
    # pass of 30 spp, weight 1 (another agent's choice)
    step = SampleMap(block=8, rows=3, columns=2, counts=(4, 40) * 3)
    return [
        _pass(scene, "left", LEFT, 22, 1, weight=64 / 22, sample_map=step,
              with_density=with_density),
        _pass(scene, "right", RIGHT, 12, 2, with_density=with_density),
        _pass(scene, "right", RIGHT, 30, 3, index=1, with_density=with_density),
    ]


def test_compose__pilot_map_and_top_up_pass__weight_flat_everywhere(cornell):
    # pilot (4 spp) + left's 10:1 map + right's two passes: one scalar a pass makes the splat
    # weight per unit area the same across the map's step, the tasks' edge and both passes
    composed = compose_sums(_passes(cornell), WIDTH, HEIGHT, pilot=_pilot(cornell, [LEFT, RIGHT]),
                            pilot_spp=4)
    total = _total(cornell, _passes(cornell), pilot=_pilot(cornell, [LEFT, RIGHT]), pilot_spp=4)
    worst, columns = _flat(total)
    assert worst < 0.08, columns
    assert composed.uncovered_pixels == 0 and composed.estimated_error is not None


def test_compose__a_task_without_its_pilot__its_passes_make_up_the_weight(cornell):
    # right's pilot never arrived: its passes take G instead of G - 4, still flat
    total = _total(cornell, _passes(cornell), pilot=_pilot(cornell, [LEFT]), pilot_spp=4)
    worst, columns = _flat(total)
    assert worst < 0.08, columns


def test_compose__passes_without_their_scalars__weight_steps(cornell):
    # the same passes added as they are (no density told): the left task weighs 64 a unit
    # area against the right's 42, and a naive sum leans to the denser task at their edge
    total = _total(cornell, _passes(cornell, with_density=False), pilot=_pilot(cornell, [LEFT, RIGHT]),
                   pilot_spp=4)
    worst, columns = _flat(total)
    assert worst > 0.2, columns


def _total(scene, tiles, *, pilot, pilot_spp):
    """The weights compose_sums adds (its image is resolve(total)): recomputed from its parts."""
    composed = compose_sums(tiles, WIDTH, HEIGHT, pilot=pilot, pilot_spp=pilot_spp)
    from magarro.agents.master_composition import _scales

    data = pilot.data.copy()
    for (tile, sums), k in zip(tiles, _scales(tiles, pilot, pilot_spp)):
        g = tile.sums_region
        data[g.y:g.y + g.height, g.x:g.x + g.width] += sums * k
    assert np.allclose(resolve(data), composed.image, rtol=1e-4, atol=1e-6)
    return data


def test_pass_scales__passes_share_by_samples_pilot_counted_once():
    # G = 4 + (100 + 300 + 400) / (10 + 10) = 44; a's passes share 40 by samples (1:3),
    # b's one pass (no pilot there) takes all 44
    passes = [PassFigures(task_id="a", pixels=10, density=2.0, samples=100),
              PassFigures(task_id="a", pixels=10, density=1.0, samples=300),
              PassFigures(task_id="b", pixels=10, density=8.0, samples=400)]
    scales = pass_scales(passes, pilot_spp=4, pilot_tasks={"a"})
    assert scales == pytest.approx([40 * 0.25 / 2, 40 * 0.75 / 1, 44 / 8])
    assert pass_scales([], pilot_spp=4) == []


@pytest.mark.parametrize("bad", [
    PassFigures(task_id="a", pixels=10, density=0.0, samples=1),
    PassFigures(task_id="a", pixels=10, density=1.0, samples=float("nan")),
    PassFigures(task_id="a", pixels=0, density=1.0, samples=1),
])
def test_pass_scales__bad_pass__clear_error(bad):
    with pytest.raises(ValueError, match="must be finite and > 0"):
        pass_scales([bad])


def test_pass_scales__passes_of_one_task_disagree_on_its_pixels__clear_error():
    with pytest.raises(ValueError, match="cover"):
        pass_scales([PassFigures(task_id="a", pixels=10, density=1.0, samples=1),
                     PassFigures(task_id="a", pixels=12, density=1.0, samples=1)])
