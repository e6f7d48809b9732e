"""Scene packages ship exactly what Mitsuba reads, and nothing from outside the allowed folders."""

from __future__ import annotations

import io
import json
import shutil
import tarfile

import numpy as np
import pytest

from magarro.agents.scene_package import ScenePackageError, pack_scene, unpack_scene
from magarro.render.scene import SceneError
from tests.scenes.conftest import scene_path


def _names(data: bytes) -> list[str]:
    return sorted(tarfile.open(fileobj=io.BytesIO(data)).getnames())


def test_pack_scene__path_and_nested_includes__ships_exactly_what_mitsuba_reads():
    names = _names(pack_scene(scene_path("search_paths")))
    assert names == ["files/parts/deep/floor.xml", "files/parts/objects.xml", "files/scene.xml",
                     "files/textures/bricks.png", "files/textures/tiles.png", "manifest.json"]
    # parts/tiles.png (a decoy Mitsuba never reads) is not shipped


def test_unpack_scene__search_paths__same_files_and_pixels_as_the_original(tmp_path):
    from magarro.render.scene import load_scene

    original = load_scene(scene_path("search_paths"))
    unpacked = unpack_scene(pack_scene(scene_path("search_paths")), tmp_path / "agent")
    assert unpacked.digest == original.digest
    assert all((tmp_path / "agent") in f.resolved.parents for f in unpacked.data_files)
    # equal up to the order in which threads add filter splats
    np.testing.assert_allclose(unpacked.render(spp=2, max_depth=4, seed=1),
                               original.render(spp=2, max_depth=4, seed=1), rtol=1e-4, atol=1e-5)


def _scene_with_texture(folder, value: str, *, default: bool = False) -> str:
    head = f'<default name="tex" value="{value}"/>' if default else ""
    ref = "$tex" if default else value
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "scene.xml").write_text(f"""<scene version="3.0.0">{head}
      <sensor type="perspective"><film type="hdrfilm"><integer name="width" value="8"/>
      <integer name="height" value="6"/></film></sensor>
      <shape type="sphere"><bsdf type="diffuse"><texture type="bitmap" name="reflectance">
      <string name="filename" value="{ref}"/></texture></bsdf></shape>
      <emitter type="constant"/></scene>""")
    return str(folder / "scene.xml")


@pytest.fixture
def outside_texture(tmp_path):
    secret = tmp_path / "elsewhere" / "secret.png"
    secret.parent.mkdir()
    shutil.copy(scene_path("search_paths").parent / "textures" / "bricks.png", secret)
    return secret


def test_pack_scene__param_default_outside_the_folder__refused_naming_the_rule(tmp_path,
                                                                              outside_texture):
    # Issue 11 item 4: a $param default is a path like any other.
    scene = _scene_with_texture(tmp_path / "user", str(outside_texture), default=True)
    with pytest.raises(ScenePackageError, match=r"secret.png .*bitmap filename.* lies outside "
                                                r"the scene's folder .*rule: inside.*--asset-dir"):
        pack_scene(scene)


def test_pack_scene__relative_path_outside__refused(tmp_path, outside_texture):
    scene = _scene_with_texture(tmp_path / "user", "../elsewhere/secret.png")
    with pytest.raises(ScenePackageError, match="rule: inside"):
        pack_scene(scene)


def test_pack_scene__asset_dir_named__shipped_and_the_agent_reads_its_copy(tmp_path,
                                                                          outside_texture):
    scene = _scene_with_texture(tmp_path / "user", str(outside_texture), default=True)
    data = pack_scene(scene, asset_dirs=[outside_texture.parent])
    assert "files/elsewhere/secret.png" in _names(data)
    outside_texture.unlink()         # the agent's machine has no such file: only the package's
    loaded = unpack_scene(data, tmp_path / "agent")
    assert [f.resolved for f in loaded.data_files] == \
        [tmp_path / "agent" / "files" / "elsewhere" / "secret.png"]


def test_pack_scene__asset_dir_missing__refused(tmp_path):
    scene = _scene_with_texture(tmp_path / "user", "x.png")
    with pytest.raises(ScenePackageError, match="--asset-dir .*no such folder"):
        pack_scene(scene, asset_dirs=[tmp_path / "nope"])


def test_pack_scene__missing_texture__mitsubas_search_list_named(tmp_path):
    scene = _scene_with_texture(tmp_path / "user", "gone.png")
    with pytest.raises(ScenePackageError, match=r"gone.png.*does not find \(searched: .*user"):
        pack_scene(scene)


def test_unpack_scene__manifest_maps_a_file_outside__refused(tmp_path, outside_texture):
    # A tampered package (a remap to a path on the agent's machine) reads nothing outside it.
    scene = _scene_with_texture(tmp_path / "user", "tex.png")
    shutil.copy(outside_texture, tmp_path / "user" / "tex.png")
    data = pack_scene(scene)
    tar_in = tarfile.open(fileobj=io.BytesIO(data))
    manifest = json.loads(tar_in.extractfile("manifest.json").read())
    manifest["remap"] = {"tex.png": "../../elsewhere/secret.png"}
    out = io.BytesIO()
    with tarfile.open(fileobj=out, mode="w") as tar:
        for member in tar_in.getmembers():
            if member.name != "manifest.json":
                tar.addfile(member, tar_in.extractfile(member))
        payload = json.dumps(manifest).encode()
        info = tarfile.TarInfo("manifest.json")
        info.size = len(payload)
        tar.addfile(info, io.BytesIO(payload))
    with pytest.raises(SceneError, match="outside the unpacked scene folder"):
        unpack_scene(out.getvalue(), tmp_path / "agent")


def test_unpack_scene__same_package_twice__unpacked_once_in_the_cache(tmp_path):
    from magarro.render.cache import scene_folder
    import hashlib

    data = pack_scene(scene_path("search_paths"))
    unpack_scene(data)
    folder = scene_folder(hashlib.sha256(data).hexdigest())
    marker = folder / ".unpacked"
    first = marker.stat().st_mtime_ns
    unpack_scene(data)
    assert marker.stat().st_mtime_ns == first          # reused, not rewritten
    assert [p.name for p in folder.parent.iterdir()] == [folder.name]   # no staging left over
