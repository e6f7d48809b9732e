"""Issue 11 item 4: a scene's `$param` file path default (or any path) pointing outside the scene
folder is neither shipped by the user's side nor read by an agent."""

from __future__ import annotations

import io
import tarfile

import numpy as np
import pytest

from magarro.agents.scene_package import ScenePackageError, pack_scene, unpack_scene
from magarro.render.scene import SceneError


@pytest.fixture(autouse=True)
def _cache_in_tmp(tmp_path, monkeypatch):
    monkeypatch.setenv("MAGARRO_CACHE_DIR", str(tmp_path / "cache"))


def _scene(value: str, *, param: bool) -> str:
    head = f'<default name="tex" value="{value}"/>' if param else ""
    return f"""<scene version="3.0.0">{head}
      <sensor type="perspective"><film type="hdrfilm"><integer name="width" value="8"/>
      <integer name="height" value="6"/></film></sensor>
      <shape type="sphere"><bsdf type="diffuse"><texture type="bitmap" name="reflectance">
      <string name="filename" value="{'$tex' if param else value}"/></texture></bsdf></shape>
      <emitter type="constant"/></scene>"""


@pytest.fixture
def secret(tmp_path):
    import mitsuba as mi

    from magarro.render.image_io import drjit_threads_at_least
    from magarro.render.variant import select_variant

    select_variant(None)
    path = tmp_path / "private" / "secret.exr"
    path.parent.mkdir()
    with drjit_threads_at_least(2):
        mi.Bitmap(np.full((4, 4, 3), 0.5, np.float32)).write(str(path))
    return path


def test_pack_scene__param_default_outside_the_folder__refused_and_not_shipped(tmp_path, secret):
    (tmp_path / "user").mkdir()
    (tmp_path / "user" / "scene.xml").write_text(_scene(str(secret), param=True))
    with pytest.raises(ScenePackageError, match=r"secret.exr .* lies outside the scene's folder"):
        pack_scene(tmp_path / "user" / "scene.xml")


def test_unpack_scene__hand_made_package_naming_an_agent_file__refused_before_reading(tmp_path,
                                                                                     secret):
    # A hostile client skips pack_scene and uploads a package whose XML names a file on the
    # agent's machine (here: `secret`), by absolute path and through a $param default.
    for param in (False, True):
        payload = _scene(str(secret), param=param).encode()
        manifest = b'{"format": 1, "kind": "xml", "name": "scene.xml", "width": null, ' \
                   b'"height": null, "baseline": null, "options": {}}'
        out = io.BytesIO()
        with tarfile.open(fileobj=out, mode="w") as tar:
            for name, data in (("files/scene.xml", payload), ("manifest.json", manifest)):
                info = tarfile.TarInfo(name)
                info.size = len(data)
                tar.addfile(info, io.BytesIO(data))
        with pytest.raises(SceneError, match="outside the unpacked scene folder"):
            unpack_scene(out.getvalue(), tmp_path / f"agent-{param}")
