"""Scene packages: what a render agent fetches from the Repository to load a scene."""

import pytest

from magarro.agents.scene_package import ScenePackageError, pack_scene, read_manifest, unpack_scene
from magarro.scenes import Baseline


def test_scene_package__builtin__loads_the_same_scene_digest(tmp_path):
    data = pack_scene("cornell", width=16, height=12, baseline=Baseline(spp=4, max_depth=3))
    loaded = unpack_scene(data, tmp_path)
    again = unpack_scene(pack_scene("cornell", width=16, height=12,
                                    baseline=Baseline(spp=4, max_depth=3)), tmp_path)
    assert (loaded.width, loaded.height) == (16, 12)
    assert loaded.baseline == Baseline(spp=4, max_depth=3)
    assert loaded.digest == again.digest


def test_scene_package__xml_with_its_folder__unpacks_and_loads(tmp_path):
    scene_dir = tmp_path / "user"
    scene_dir.mkdir()
    (scene_dir / "scene.xml").write_text("""<scene version="3.0.0">
  <integrator type="path"><integer name="max_depth" value="4"/></integrator>
  <sensor type="perspective"><film type="hdrfilm"><integer name="width" value="8"/>
  <integer name="height" value="8"/></film><sampler type="independent">
  <integer name="sample_count" value="2"/></sampler></sensor>
  <emitter type="constant"/></scene>""")
    data = pack_scene(scene_dir / "scene.xml")
    assert read_manifest(data)["kind"] == "xml"
    loaded = unpack_scene(data, tmp_path / "agent")
    assert (loaded.width, loaded.height, loaded.baseline.max_depth) == (8, 8, 4)


def test_scene_package__missing_file__error_names_it(tmp_path):
    with pytest.raises(ScenePackageError, match="nope.xml"):
        pack_scene(tmp_path / "nope.xml")


def test_scene_package__random_bytes__refused_as_not_a_package():
    with pytest.raises(ScenePackageError, match="not a scene package"):
        read_manifest(b"\x00garbage" * 10)


def _xml(mesh_line=""):
    return f"""<scene version="3.0.0">
  <sensor type="perspective"><film type="hdrfilm"><integer name="width" value="8"/>
  <integer name="height" value="8"/></film></sensor>{mesh_line}
  <emitter type="constant"/></scene>"""


def test_scene_package__xml__ships_only_the_files_it_references(tmp_path):
    import io
    import tarfile

    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "a.ply").write_bytes(b"ply")
    (tmp_path / "unrelated.bin").write_bytes(b"x" * 1000)
    (tmp_path / "s.xml").write_text(_xml('<shape type="ply"><string name="filename" '
                                         'value="meshes/a.ply"/></shape>'))
    names = tarfile.open(fileobj=io.BytesIO(pack_scene(tmp_path / "s.xml"))).getnames()
    assert sorted(names) == ["files/meshes/a.ply", "files/s.xml", "manifest.json"]


def test_scene_package__missing_mesh__error_names_it(tmp_path):
    (tmp_path / "s.xml").write_text(_xml('<shape type="ply"><string name="filename" '
                                         'value="gone.ply"/></shape>'))
    with pytest.raises(ScenePackageError, match="gone.ply"):
        pack_scene(tmp_path / "s.xml")


def test_scene_package__reference_outside_the_folder__refused(tmp_path):
    (tmp_path / "inner").mkdir()
    (tmp_path / "secret.ply").write_bytes(b"ply")
    (tmp_path / "inner" / "s.xml").write_text(_xml('<shape type="ply"><string name="filename" '
                                                   'value="../secret.ply"/></shape>'))
    with pytest.raises(ScenePackageError, match="outside the scene's folder"):
        pack_scene(tmp_path / "inner" / "s.xml")


def test_scene_package__broken_xml__error_names_the_file(tmp_path):
    (tmp_path / "bad.xml").write_text("<scene><sensor>")
    with pytest.raises(ScenePackageError, match="bad.xml: Mitsuba could not parse it: .*Start-end tags mismatch"):
        pack_scene(tmp_path / "bad.xml")
