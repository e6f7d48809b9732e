"""Scenes load as Mitsuba loads them: integrator, depth, files; checked before any render."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from magarro.render.scene import SceneError, load_scene
from tests.scenes.conftest import plain_mitsuba, scene_path


def test_load_scene__unbounded_depth__kept_as_minus_one():
    scene = load_scene(scene_path("envmap_glass"))
    assert scene.baseline.max_depth == -1
    assert scene.own_depths == (-1, 5)
    assert scene.integrator(-1, 5) is scene.integrator(-1, 5)


def test_load_scene__exr_envmap_with_one_drjit_thread__loads_without_deadlock(tmp_path):
    # One drjit thread per agent: a plain mi.load_file of an EXR deadlocks; load_scene must not.
    code = textwrap.dedent(f"""
        import drjit as dr
        from magarro.render.scene import load_scene
        from magarro.render.variant import select_variant
        select_variant(None)
        dr.set_thread_count(1)
        scene = load_scene({str(scene_path("envmap_glass"))!r})
        assert dr.thread_count() == 1, dr.thread_count()
        image = scene.render(spp=2, max_depth=4)
        print("rendered", float(image.mean()))
    """)
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                         env={"MAGARRO_CACHE_DIR": str(tmp_path), "PATH": "/usr/bin:/bin"})
    assert run.returncode == 0, run.stderr
    assert "rendered" in run.stdout


def test_integrator__scene_settings__is_the_scenes_own_object():
    scene = load_scene(scene_path("hidden_emitters"))
    assert scene.baseline.max_depth == 5
    assert scene.integrator(5, 5) is scene._scene.integrator()


def test_integrator__other_depth__same_type_with_hide_emitters_kept():
    scene = load_scene(scene_path("hidden_emitters"))
    rebuilt = scene.integrator(3, 2)
    assert rebuilt is not scene._scene.integrator()
    assert rebuilt.class_name() == scene._scene.integrator().class_name() == "PathIntegrator"
    assert rebuilt.hide_emitters and scene._scene.integrator().hide_emitters
    assert "max_depth = 3" in str(rebuilt) and "rr_depth = 2" in str(rebuilt)


def test_integrator__hide_emitters_scene__emitters_stay_hidden_at_another_depth():
    # The area light faces the camera: hidden, its pixels show what lies behind it, not 5,4,3.
    scene = load_scene(scene_path("hidden_emitters"))
    own = scene.render(spp=8, max_depth=5, seed=1)
    shallower = scene.render(spp=8, max_depth=4, seed=1)
    assert own.max() < 3 and shallower.max() < 3


def _write(tmp_path, integrator: str) -> str:
    path = tmp_path / "scene.xml"
    path.write_text(f"""<scene version="3.0.0">{integrator}
      <sensor type="perspective"><film type="hdrfilm"><integer name="width" value="8"/>
      <integer name="height" value="6"/></film></sensor>
      <shape type="sphere"><bsdf type="diffuse"/></shape><emitter type="constant"/></scene>""")
    return str(path)


def test_integrator__aov_wrapper__kept_with_the_inner_depth_changed(tmp_path):
    scene = load_scene(_write(tmp_path, """<integrator type="aov">
        <string name="aovs" value="nn:sh_normal"/>
        <integrator type="path" name="inner"><integer name="max_depth" value="7"/></integrator>
        </integrator>"""))
    assert scene.baseline.max_depth == 7
    rebuilt = scene.integrator(3, 5)
    assert rebuilt.class_name() == "AOVIntegrator"
    assert "max_depth = 3" in str(rebuilt) and "nn.X" in str(rebuilt)
    assert scene.render(spp=2, max_depth=3).shape == (6, 8, 3)


def test_integrator__direct__depth_does_not_apply(tmp_path):
    scene = load_scene(_write(tmp_path, '<integrator type="direct"/>'))
    rebuilt = scene.integrator(3, 5)
    assert rebuilt.class_name() == "DirectIntegrator"
    assert scene.depth_applies is False


def test_load_scene__no_integrator__mitsubas_default_depth(tmp_path):
    scene = load_scene(_write(tmp_path, ""))
    assert scene.baseline.max_depth == -1
    assert scene.render(spp=2, max_depth=-1).shape == (6, 8, 3)


def test_load_scene__particle_tracer__splats_to_the_film():
    scene = load_scene(scene_path("particle_lights"))
    assert scene.splats_to_film
    assert scene.baseline.max_depth == 6
    assert not load_scene(scene_path("hidden_emitters")).splats_to_film


def test_load_scene__path_and_nested_includes__resolved_as_mitsuba_does():
    scene = load_scene(scene_path("search_paths"))
    found = sorted(f.resolved.relative_to(scene_path("search_paths").parent).as_posix()
                   for f in scene.data_files)
    # tiles.png through <path value="textures"/>, not the decoy beside the including file;
    # bricks.png through the $floor_texture default in parts/deep/floor.xml.
    assert found == ["textures/bricks.png", "textures/tiles.png"]
    assert [p.name for p in scene.xml_files] == ["scene.xml", "objects.xml", "floor.xml"]


@pytest.mark.parametrize("name", ["envmap_glass", "particle_lights", "hidden_emitters",
                                  "search_paths", "staircase"])
def test_load_scene__public_style_scene__same_pixels_as_mitsuba_load_file(name):
    # Same file, same spp and seed, whole image: the loader changed nothing Mitsuba would do.
    scene = load_scene(scene_path(name))
    spp = 4
    ours = scene.render(spp=spp, max_depth=scene.baseline.max_depth, seed=3)
    plain = plain_mitsuba(scene_path(name), spp=spp, seed=3)
    assert ours.shape == plain.shape
    np.testing.assert_allclose(ours, plain, rtol=1e-4, atol=1e-5)


def test_load_scene__nan_radiance__named_before_rendering_in_under_5s(tmp_path):
    path = tmp_path / "nan.xml"
    path.write_text(scene_path("hidden_emitters").read_text().replace(
        '<rgb name="radiance" value="5, 4, 3"/>', '<rgb name="radiance" value="5, nan, 3"/>'))
    started = time.perf_counter()
    with pytest.raises(SceneError, match=r"emitter .*AreaLight.* non-finite radiance"):
        load_scene(path)
    assert time.perf_counter() - started < 5


def test_load_scene__inf_intensity__named(tmp_path):
    path = tmp_path / "inf.xml"
    path.write_text(scene_path("particle_lights").read_text().replace(
        '<rgb name="intensity" value="4, 6, 10"/>', '<rgb name="intensity" value="4, inf, 10"/>'))
    with pytest.raises(SceneError, match=r"PointLight.* non-finite intensity"):
        load_scene(path)


def test_load_scene__old_scene__mitsubas_own_message_names_the_element():
    with pytest.raises(SceneError, match=r"line 12.*unexpected <lookAt> element"):
        load_scene(scene_path("old_0_5"))


def test_load_scene__size_override__film_of_that_size_with_the_scenes_integrator():
    scene = load_scene(scene_path("staircase"), width=24, height=18)
    assert (scene.width, scene.height) == (24, 18)
    assert scene.baseline == load_scene(scene_path("staircase")).baseline
