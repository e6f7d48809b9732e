"""`magarro render` on the public-style scenes: refused up front with Mitsuba's words, or rendered
by the agents and matching plain Mitsuba on the same file within noise."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest

from magarro.render.image_io import read_exr
from tests.process_group import stop_group
from tests.scenes.conftest import plain_mitsuba, scene_path, trimmed_relmse


def magarro(*args, cwd, env=None, timeout=300):
    return subprocess.run([sys.executable, "-m", "magarro.agents.cli", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)


def refused_up_front(tmp_path, scene: str, old: str, new: str) -> str:
    """Renders `scene` with `old` replaced by `new`; asserts a refusal (exit 1) in under 5 s
    before any platform or agent started; Mitsuba's or MAgarRO's message (stderr)."""
    broken = tmp_path / "scene.xml"
    text = scene_path(scene).read_text()
    assert old in text
    broken.write_text(text.replace(old, new))
    started = time.perf_counter()
    run = magarro("render", str(broken), "-o", str(tmp_path / "out.png"), cwd=tmp_path)
    seconds = time.perf_counter() - started
    assert run.returncode == 1, run.stdout + run.stderr
    assert seconds < 5, seconds
    assert not (tmp_path / "runs").exists()       # no platform, no agent was started
    return run.stderr


def test_render__typo_in_scene__mitsubas_message_in_under_5s_before_any_agent(tmp_path):
    stderr = refused_up_front(tmp_path, "hidden_emitters", '<float name="fov" value="40"/>',
                              '<float name="fvo" value="40"/>')
    assert "Mitsuba could not load it" in stderr and "fvo" in stderr, stderr


def test_render__nan_emitter__named_in_under_5s_before_any_agent(tmp_path):
    # Issue 11 item 19: it used to fail after 90 s with "no render agent left that may bid".
    stderr = refused_up_front(tmp_path, "hidden_emitters",
                              '<rgb name="radiance" value="0.6, 0.7, 0.9"/>',
                              '<rgb name="radiance" value="nan"/>')
    assert "non-finite radiance" in stderr and "ConstantBackgroundEmitter" in stderr, stderr


def test_render__file_outside_the_scene_folder__refused_naming_the_rule(tmp_path):
    # the scene's <path> names a texture folder elsewhere on this machine
    shutil.copytree(scene_path("search_paths").parent, tmp_path / "user")
    shutil.rmtree(tmp_path / "user" / "textures")
    scene = tmp_path / "user" / "scene.xml"
    scene.write_text(scene.read_text().replace(
        '<path value="textures"/>',
        f'<path value="{scene_path("search_paths").parent / "textures"}"/>'))
    started = time.perf_counter()
    run = magarro("render", str(scene), "-o", str(tmp_path / "out.png"), cwd=tmp_path)
    assert run.returncode == 1
    assert "textures/bricks.png" in run.stderr and "rule: inside" in run.stderr, run.stderr
    assert time.perf_counter() - started < 5 and not (tmp_path / "runs").exists()


@pytest.fixture(scope="module")
def served_farm(tmp_path_factory):
    """`magarro serve --agents 2 --threads 2`: two render agents with one drjit thread each (on
    the user's cache folder, where their benchmark is usually cached already)."""
    folder = tmp_path_factory.mktemp("served")
    env = dict(os.environ)
    serve = subprocess.Popen([sys.executable, "-m", "magarro.agents.cli", "serve", "--agents",
                              "2", "--threads", "2"], cwd=folder, env=env,
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                             start_new_session=True)
    try:
        line = serve.stdout.readline()
        assert line.startswith("farm up:"), line + serve.stdout.read()
        address = line.split("xmpp=")[1].split()[0]
        ams = line.split("ams=")[1].split()[0]
        token_file = line.split("token-file=")[1].split()[0]  # admission (docs/security.md)
        certificate = line.split("certificate=")[1].split()[0]
        yield folder, env, ["--xmpp", address, "--ams", ams, "--token-file", token_file,
                            "--ca-file", certificate]
    finally:
        stop_group(serve)


def _render_and_compare(served_farm, name: str, *extra: str, spp: int | None = None,
                        integrator: dict | None = None):
    """(report, relMSE of ours, relMSEs of six plain Mitsuba seeds, (brightness ratio of ours, of each plain seed))."""
    folder, env, platform = served_farm
    path = scene_path(name)
    from magarro.render.scene import load_scene
    spp = spp or load_scene(path).baseline.spp
    reference = plain_mitsuba(path, spp=16 * spp, seed=987_654_321, integrator=integrator)
    np.save(folder / f"{name}-ref.npy", reference)
    out = folder / f"{name}.png"
    run = magarro("render", str(path), "-o", str(out), "--opt", "VS", "--reference",
                  str(folder / f"{name}-ref.npy"), *extra, *platform, cwd=folder, env=env)
    assert run.returncode == 0, run.stdout + run.stderr
    ours = read_exr(out.with_suffix(".exr"))
    plains = [plain_mitsuba(path, spp=spp, seed=s, integrator=integrator) for s in range(1, 7)]
    plain = [trimmed_relmse(image, reference) for image in plains]
    report = json.loads(out.with_suffix(".json").read_text())
    brightness = (ours.mean() / reference.mean(), [image.mean() / reference.mean() for image in plains])
    return report, trimmed_relmse(ours, reference), plain, brightness


def _within_noise(ours: float, plain: list[float], brightness: tuple[float, list[float]]) -> None:
    # One farm render (its task seeds are fixed) against six plain seeds: 1.1x the plain mean,
    # with the plain seeds' own spread allowed (a single image's relMSE spreads by 5-9%). The
    # mean brightness within 1.5%, or within 3 standard deviations of the plain seeds' own
    # brightness where that is wider (the particle tracer's spreads by about 2.4%).
    assert ours <= 1.1 * np.mean(plain) + 2 * np.std(plain), (ours, plain)
    ratio, plain_ratios = brightness
    assert abs(ratio - 1) <= max(0.015, 3 * float(np.std(plain_ratios))), (ratio, plain_ratios)


@pytest.mark.slow
def test_render__exr_envmap_one_thread_per_agent__matches_plain_mitsuba(served_farm):
    report, ours, plain, brightness = _render_and_compare(served_farm, "envmap_glass")
    assert report["baseline"]["max_depth"] == -1 and report["baseline"]["departures"] == []
    assert report["baseline"]["integrator"] == "volpath(max_depth=-1)"
    _within_noise(ours, plain, brightness)


@pytest.mark.slow
def test_render__spp_alone__the_scenes_depth_and_hide_emitters_kept(served_farm):
    report, ours, plain, brightness = _render_and_compare(served_farm, "hidden_emitters",
                                                          "--spp", "8", spp=8)
    baseline = report["baseline"]
    assert (baseline["spp"], baseline["max_depth"]) == (8, 5)
    assert baseline["departures"] == ["--spp 8 instead of the scene's 32 samples per pixel"]
    # rules samples move samples between tasks (a task may get more than 8: its budget is in
    # seconds, tests/rules/test_sample_allocation.py), the depth is the scene's
    assert all(t["max_depth"] <= 5 for t in report["per_task"])
    _within_noise(ours, plain, brightness)


@pytest.mark.slow
def test_render__particle_tracer__matches_plain_mitsuba(served_farm):
    report, ours, plain, brightness = _render_and_compare(served_farm, "particle_lights")
    assert report["baseline"]["integrator"] == "ptracer(max_depth=6)"
    _within_noise(ours, plain, brightness)


@pytest.mark.slow
def test_render__max_depth_alone__path_and_includes_shipped_and_the_scenes_samples_kept(
        served_farm):
    # The agents read only the shipped copies of <path>- and include-resolved files.
    report, ours, plain, brightness = _render_and_compare(
        served_farm, "search_paths", "--max-depth", "2",
        integrator={"type": "path", "max_depth": 2})
    baseline = report["baseline"]
    assert (baseline["spp"], baseline["max_depth"]) == (16, 2)
    assert baseline["departures"] == ["--max-depth 2 instead of the scene's depth 4"]
    _within_noise(ours, plain, brightness)
