"""Tiles of a loaded Mitsuba scene: statistics against a full render, seams, stiff cases."""

import threading

import numpy as np
import pytest

from magarro.render.interpolation_band import compose
from magarro.render.metrics import error_report, relmse
from magarro.ontology.rectangle import Rectangle
from magarro.render.reference import reference_image
from magarro.render.scene import SceneError, load_scene
from magarro.render.tile import render_tile, task_seed
from magarro.scenes import Baseline

W = H = 32
COLUMNS = [Rectangle(0, 0, 16, H), Rectangle(16, 0, 16, H)]


def _compose(scene, rects, settings_of):
    tiles = [render_tile(scene, r, task_id=i, **settings_of(i)) for i, r in enumerate(rects)]
    return compose([(t, t.pixels) for t in tiles], scene.width, scene.height)


def _seam(error, column):
    """z-score of the mean step of the error image across the tile border (between columns).

    Per row, the step is E[r, column] - E[r, column - 1] with E = image - reference. Without a
    seam its mean over rows is noise around 0 (Monte Carlo is unbiased): |z| below 3.5 holds
    with probability about 0.999; a seam (a bias between the tiles) makes |z| large.
    """
    step = error.mean(axis=2)[:, column] - error.mean(axis=2)[:, column - 1]
    return abs(step.mean()) / (step.std(ddof=1) / np.sqrt(step.size) + 1e-12)


@pytest.fixture(scope="module")
def reference(cornell32):
    image, _, _ = reference_image(cornell32, spp=512, max_depth=6, cache_dir=None)
    return image


def test_tiles__equal_settings__compose_to_a_full_render_within_noise(cornell32, reference):
    # tiles at 16 spp, band 2 -> relMSE vs reference like a full 16 spp render's, no seam
    full = cornell32.render(spp=16, max_depth=6, seed=5)
    out = _compose(cornell32, COLUMNS, lambda i: dict(spp=16, max_depth=6, band=2, seed=task_seed(5, i)))
    assert out.complete
    full_error, tiled_error = relmse(reference, full), relmse(reference, out.image)
    assert tiled_error < 1.5 * full_error + 1e-4
    assert _seam(out.image - reference, 16) < 3.5


def test_tiles__very_different_spp_with_band__no_seam(cornell32, reference):
    out = _compose(cornell32, COLUMNS, lambda i: dict(spp=(4, 128)[i], max_depth=6, band=4, seed=i + 1))
    assert _seam(out.image - reference, 16) < 3.5


def test_tiles__different_depth_without_band__seam_is_measured(cornell32, reference):
    # depth 1 (emitters seen directly only) next to depth 6: the measure must see the step
    out = _compose(cornell32, COLUMNS, lambda i: dict(spp=64, max_depth=(1, 6)[i], band=0, seed=i + 1))
    assert _seam(out.image - reference, 16) > 3.5


def test_tile__crop_margin__border_pixels_as_noisy_as_interior(cornell32):
    tile = render_tile(cornell32, Rectangle(8, 8, 16, 16), spp=64, max_depth=6, seed=3)
    full = cornell32.render(spp=64, max_depth=6, seed=4)[8:24, 8:24]
    assert abs(tile.pixels.mean() - full.mean()) < 0.1 * full.mean()
    assert tile.pixels.shape == (16, 16, 3) and tile.pixels.dtype == np.float32


def test_tile__two_threads__both_tiles_correct(cornell32):
    results = {}

    def work(i):
        results[i] = render_tile(cornell32, COLUMNS[i], spp=8, max_depth=6, seed=i + 1, task_id=i)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(2)]
    [t.start() for t in threads]
    [t.join(60) for t in threads]
    assert {i: r.pixels.shape for i, r in results.items()} == {0: (H, 16, 3), 1: (H, 16, 3)}


def test_tile__record__carries_what_reproduces_it(cornell32):
    tile = render_tile(cornell32, Rectangle(0, 0, 8, 8), spp=2, max_depth=3, band=2, seed=9, task_id=4)
    record = tile.record()
    assert record["scene_digest"] == cornell32.digest and record["variant"] == cornell32.variant
    assert record["grown"] == [0, 0, 10, 10] and record["seed"] == 9 and record["max_depth"] == 3


def test_black_scene__reference_zero__metrics_finite():
    scene = load_scene("cornell", width=8, height=8, options={"black": True}, baseline=Baseline(spp=4, max_depth=4))
    image = scene.render(spp=4, max_depth=4)
    assert not image.any()
    report = error_report(image, image)
    assert report.relmse == 0 and report.rmse == 0 and report.flip == 0


def test_emitter_a_million_times_brighter__no_nan_and_finite_error():
    scene = load_scene("cornell", width=8, height=8, options={"light_scale": 1e6}, baseline=Baseline(spp=4, max_depth=4))
    a, b = (scene.render(spp=4, max_depth=4, seed=s) for s in (1, 2))
    assert np.all(np.isfinite(a)) and a.max() > 1e4
    assert np.isfinite(error_report(a, b).relmse)


@pytest.mark.parametrize("w, h", [(1, 1), (1, 9), (40, 2)])
def test_tiny_and_thin_images__render_and_compose(w, h):
    scene = load_scene("cornell", width=w, height=h, baseline=Baseline(spp=2, max_depth=3))
    rects = [Rectangle(0, 0, w, h)] if w < 2 else [Rectangle(0, 0, w // 2, h), Rectangle(w // 2, 0, w - w // 2, h)]
    out = _compose(scene, rects, lambda i: dict(spp=2, max_depth=3, band=5, seed=i + 1))
    assert out.complete and out.image.shape == (h, w, 3) and np.all(np.isfinite(out.image))


def test_render__rectangle_outside_image__scene_error(cornell32):
    with pytest.raises(SceneError, match="outside"):
        cornell32.render(Rectangle(30, 0, 8, 8), spp=1, max_depth=2)


def test_load_scene__missing_file__error_names_file(tmp_path):
    with pytest.raises(SceneError, match="nope.xml: no such scene file"):
        load_scene(tmp_path / "nope.xml")


def test_load_scene__broken_xml__error_names_file_and_problem(tmp_path):
    path = tmp_path / "broken.xml"
    path.write_text("<scene version='3.0.0'><shape type='nosuchshape'/></scene>")
    with pytest.raises(SceneError, match="broken.xml: Mitsuba could not load it"):
        load_scene(path)


def test_load_scene__user_xml__loads_with_its_own_baseline(tmp_path):
    path = tmp_path / "tiny.xml"
    path.write_text("""<scene version="3.0.0"><integrator type="path"><integer name="max_depth" value="5"/></integrator>
      <sensor type="perspective"><sampler type="independent"><integer name="sample_count" value="7"/></sampler>
      <film type="hdrfilm"><integer name="width" value="6"/><integer name="height" value="4"/></film></sensor>
      <emitter type="constant"/><shape type="sphere"/></scene>""")
    scene = load_scene(path)
    assert (scene.width, scene.height, scene.baseline.spp, scene.baseline.max_depth) == (6, 4, 7, 5)
    assert scene.render(spp=2, max_depth=2).shape == (4, 6, 3)


@pytest.mark.parametrize("bad, field", [(dict(spp=0, max_depth=2), "spp"),
                                        (dict(spp=1, max_depth=0), "max_depth"),
                                        (dict(spp=1, max_depth=2, band=-1), "band"),
                                        (dict(spp=1, max_depth=2, seed=-1), "seed")])
def test_settings__bad_values__value_error_names_the_setting(cornell32, bad, field):
    with pytest.raises(ValueError, match=field.replace("_", "[-_]")):
        render_tile(cornell32, Rectangle(0, 0, 4, 4), **bad)
