"""`magarro render` refuses bad input before it starts anything."""

import subprocess
import sys


def magarro(*args, cwd):
    return subprocess.run([sys.executable, "-m", "magarro.agents.cli", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=120)


def test_render__broken_scene_file__one_line_naming_the_file_exit_1(tmp_path):
    (tmp_path / "broken.xml").write_text("<scene><sensor>")
    run = magarro("render", "broken.xml", "-o", "out.png", cwd=tmp_path)
    assert run.returncode == 1
    assert "broken.xml: Mitsuba could not load it: " in run.stderr
    assert "Start-end tags mismatch" in run.stderr       # Mitsuba's own words
    assert not (tmp_path / "runs").exists()   # no platform was started for it


def test_render__missing_scene__error_lists_the_builtins(tmp_path):
    run = magarro("render", "nope.xml", "-o", "out.png", cwd=tmp_path)
    assert run.returncode == 1
    assert "nope.xml" in run.stderr and "cornell" in run.stderr
