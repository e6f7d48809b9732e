"""What each frame of `magarro submit --frames` loads, and the refusals before anything is sent."""

from pathlib import Path

import pytest

from magarro.agents.commands.submit import frame_sources
from magarro.agents.scene_package import ScenePackageError, pack_scene, read_manifest
from magarro.render.scene import SceneError, load_scene

DATA = Path(__file__).parent / "data"


def test_an_xml_scene_takes_each_frame_as_its_frame_parameter():
    scene = str(DATA / "moving_sphere.xml")
    assert frame_sources(scene, [1, 3]) == [(scene, {"frame": "1"}), (scene, {"frame": "3"})]
    assert frame_sources(scene, None) == [(scene, None)]


def test_a_numbered_sequence_names_one_file_per_frame(tmp_path):
    for frame in (1, 2):
        (tmp_path / f"shot_{frame:04d}.xml").write_text((DATA / "moving_sphere.xml").read_text())
    pattern = str(tmp_path / "shot_%04d.xml")
    assert frame_sources(pattern, [1, 2]) == [(str(tmp_path / "shot_0001.xml"), None),
                                              (str(tmp_path / "shot_0002.xml"), None)]
    with pytest.raises(ValueError, match="1 frame file.* missing, first .*shot_0003.xml"):
        frame_sources(pattern, [1, 2, 3])


def test_a_builtin_scene_has_no_frames():
    with pytest.raises(ValueError, match=r"--frames needs a Mitsuba XML scene with a \$frame"):
        frame_sources("cornell", [1, 2])


def test_frames_change_the_scene_and_its_package_carries_the_frame():
    first = load_scene(DATA / "moving_sphere.xml", params={"frame": "1"})
    second = load_scene(DATA / "moving_sphere.xml", params={"frame": "2"})
    assert first.digest != second.digest
    manifest = read_manifest(pack_scene(DATA / "moving_sphere.xml", params={"frame": "2"}))
    assert manifest["params"] == {"frame": "2"}


def test_a_scene_without_frame_parameter_is_refused_by_mitsuba(tmp_path):
    still = tmp_path / "still.xml"
    still.write_text((DATA / "moving_sphere.xml").read_text()
                     .replace('<default name="frame" value="1"/>', "")
                     .replace('<translate x="$frame" y="0"/>', ""))
    with pytest.raises(SceneError, match=r"(?s)unused parameters.*\$frame=1"):
        load_scene(still, params={"frame": "1"})
    with pytest.raises(ScenePackageError, match=r"\$frame=1"):
        pack_scene(still, params={"frame": "1"})
