"""Scene builders, the all-background scene, EXR I/O with one drjit thread, fireflies."""

import numpy as np
import pytest

from magarro.render.image_io import read_exr, to_srgb8, write_exr, write_png
from magarro.render.importance import importance_map
from magarro.render.interpolation_band import compose
from magarro.render.partition import partition
from magarro.ontology.rectangle import Rectangle
from magarro.render.scene import load_scene
from magarro.ontology.rendering import TileSpec
from magarro.render.tile import RenderedTile
from magarro.scenes import PAPER, baseline, builder
from magarro.scenes.ply import bumpy_sphere

EMPTY = """<scene version="3.0.0"><sensor type="perspective"><sampler type="independent">
  <integer name="sample_count" value="4"/></sampler><film type="hdrfilm"><integer name="width" value="16"/>
  <integer name="height" value="12"/></film></sensor></scene>"""


def test_hetero__dense_mesh__over_100000_faces_facing_outwards():
    vertices, faces = bumpy_sphere(rings=224, segments=224)
    assert len(faces) > 100_000
    normals = np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]], vertices[faces[:, 2]] - vertices[faces[:, 0]])
    outward = (normals * vertices[faces].mean(axis=1)).sum(axis=1)
    assert (outward >= 0).mean() > 0.99


def test_builders__keyword_only_and_paper_baseline():
    with pytest.raises(TypeError):
        builder("cornell")(32, 32)
    assert baseline("hetero") == PAPER and (PAPER.spp, PAPER.max_depth) == (1024, 8)
    with pytest.raises(KeyError, match="built-ins: cornell, hetero"):
        builder("teapot")


def test_hetero__cost_per_pixel__varies_more_than_10x_in_path_units():
    scene = load_scene("hetero", width=32, height=24)
    cost = scene.path_counts(32, 24, spp=4, max_depth=8).cost()
    assert cost.max() / cost.min() > 10


def test_all_background_scene__black_image_and_background_only_tasks(tmp_path):
    path = tmp_path / "empty.xml"
    path.write_text(EMPTY)
    scene = load_scene(path)
    assert not scene.render(spp=2, max_depth=2).any()
    p = partition(importance_map(scene, spp=2), level=3, tasks=4, min_size=2)
    assert all(t.background_only for t in p.tasks)
    assert any("background-only" in note for note in p.left_out)


@pytest.mark.timeout(60)
def test_exr__one_drjit_thread__written_and_read_without_deadlock(tmp_path):
    import drjit as dr

    image = np.random.default_rng(0).random((5, 7, 3)).astype(np.float32)
    before = dr.thread_count()
    dr.set_thread_count(1)
    try:
        write_exr(tmp_path / "a.exr", image)
        back = read_exr(tmp_path / "a.exr")
    finally:
        dr.set_thread_count(before)
    assert np.allclose(back, image)


def test_write__nan_image__refused_not_hidden(tmp_path):
    image = np.zeros((2, 2, 3), np.float32)
    image[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        write_png(tmp_path / "a.png", image)


def test_compose__firefly_near_float32_max__stays_finite():
    w, h = 8, 4
    image = np.full((h, w, 3), 0.5)
    image[1, 4] = 3e38
    tiles = []
    for i, rect in enumerate([Rectangle(0, 0, 4, h), Rectangle(4, 0, 4, h)]):
        spec = TileSpec(scene_sha256="d" * 64, image_width=w, image_height=h, rect=rect, band=2,
                        spp=1, max_depth=1, seed=0, variant="llvm_ad_rgb")
        tiles.append(RenderedTile(task_id=i, spec=spec, seconds=0.0,
                                  pixels=image[spec.tile.slices].astype(np.float32)))
    out = compose([(t, t.pixels) for t in tiles], w, h)
    assert np.all(np.isfinite(out.image)) and out.image.max() > 1e38
    assert to_srgb8(out.image).max() == 255
