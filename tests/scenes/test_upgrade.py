"""`magarro upgrade`: a Mitsuba 0.x scene rewritten for Mitsuba 3, or Mitsuba's reason why not."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from magarro.scenes.upgrade import UpgradeError, snake_case, upgrade_file, upgrade_text
from tests.scenes.conftest import plain_mitsuba, scene_path


@pytest.mark.parametrize("old, new", [("toWorld", "to_world"), ("maxDepth", "max_depth"),
                                      ("intIOR", "int_ior"), ("diffuseReflectance",
                                                              "diffuse_reflectance"),
                                      ("to_world", "to_world"), ("fov", "fov")])
def test_snake_case__camel_case_names__mitsuba_3_names(old, new):
    assert snake_case(old) == new


def test_upgrade_text__lookat_and_names__renamed_ids_and_values_untouched():
    text, changes = upgrade_text("""<scene version="0.5.0"><!-- keep me -->
      <bsdf type="diffuse" id="myBSDF"><string name="fileName" value="someTexture.png"/></bsdf>
      <sensor type="perspective"><transform name="toWorld"><lookAt origin="0,0,1" target="0,0,0"
      up="0,1,0"/></transform></sensor></scene>""")
    assert '<scene version="3.0.0">' in text and "<lookat " in text and "<lookAt" not in text
    assert 'name="to_world"' in text and 'name="file_name"' in text
    assert 'id="myBSDF"' in text and 'value="someTexture.png"' in text and "keep me" in text
    assert "<lookAt> -> <lookat> (1x)" in changes and "property toWorld -> to_world (1x)" in changes


def test_upgrade_text__not_a_scene__refused():
    with pytest.raises(UpgradeError, match="root element is <html>"):
        upgrade_text("<html/>")


def test_upgrade_file__0_5_scene__loads_and_renders_as_the_upgraded_file(tmp_path):
    new = scene_path("old_0_5").parent / "scene.upgraded.xml"
    try:
        result = upgrade_file(scene_path("old_0_5"), new)
        assert result.problem is None, result.problem
        from magarro.render.scene import load_scene
        scene = load_scene(new)
        assert (scene.baseline.max_depth, scene.baseline.rr_depth, scene.baseline.spp) == (6, 4, 16)
        ours = scene.render(spp=4, max_depth=6, rr_depth=4, seed=2)
        assert np.allclose(ours, plain_mitsuba(new, spp=4, seed=2), rtol=1e-4, atol=1e-5)
    finally:
        new.unlink(missing_ok=True)


def test_upgrade_file__removed_plugin__mitsubas_message_names_the_element(tmp_path):
    old = tmp_path / "old.xml"
    old.write_text(scene_path("old_0_5").read_text().replace('type="roughplastic"', 'type="phong"'))
    result = upgrade_file(old, tmp_path / "new.xml")
    assert (tmp_path / "new.xml").is_file()
    assert result.problem is not None and "phong" in result.problem and "line" in result.problem


def test_upgrade_command__exit_codes_and_messages(tmp_path):
    old = tmp_path / "old.xml"
    old.write_text(scene_path("old_0_5").read_text())
    ok = subprocess.run([sys.executable, "-m", "magarro.agents.cli", "upgrade", str(old), "-o",
                         str(tmp_path / "new.xml")], capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0, ok.stderr
    assert "loads in Mitsuba 3" in ok.stdout
    old.write_text(old.read_text().replace('type="roughplastic"', 'type="phong"'))
    bad = subprocess.run([sys.executable, "-m", "magarro.agents.cli", "upgrade", str(old), "-o",
                          str(tmp_path / "new2.xml")], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 1
    assert "change this by hand" in bad.stderr and "phong" in bad.stderr
