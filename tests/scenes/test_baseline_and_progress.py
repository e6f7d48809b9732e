"""The baseline is the scene's own, each flag overriding only what it names; phases shown."""

from __future__ import annotations

import pytest

from magarro.agents.client import Progress, phase_of
from magarro.agents.progress_line import progress_text
from magarro.agents.render_summary import baseline_report, summary_text
from magarro.agents.work_settings import scene_baseline
from magarro.ontology.blackboard import BbRow, TaskState
from magarro.render.scene import load_scene
from tests.scenes.conftest import scene_path


@pytest.fixture(scope="module")
def staircase():
    return load_scene(scene_path("staircase"), width=16, height=12)


def test_scene_baseline__spp_alone__the_scenes_depth_kept(staircase):
    baseline, departures = scene_baseline(staircase, spp=64, max_depth=None)
    assert (baseline.spp, baseline.max_depth, baseline.rr_depth) == (64, 65, 5)
    assert departures == ["--spp 64 instead of the scene's 256 samples per pixel"]


def test_scene_baseline__max_depth_alone__the_scenes_samples_kept(staircase):
    baseline, departures = scene_baseline(staircase, spp=None, max_depth=4)
    assert (baseline.spp, baseline.max_depth) == (256, 4)
    assert departures == ["--max-depth 4 instead of the scene's depth 65"]


def test_scene_baseline__unbounded_scene__named_as_unbounded():
    scene = load_scene(scene_path("envmap_glass"), width=8, height=6)
    baseline, departures = scene_baseline(scene, spp=None, max_depth=8)
    assert baseline.max_depth == 8 and "unbounded depth (-1)" in departures[0]
    assert scene_baseline(scene, spp=None, max_depth=None)[0].max_depth == -1


def test_scene_baseline__flags_equal_to_the_scene__no_departure(staircase):
    assert scene_baseline(staircase, spp=256, max_depth=65)[1] == []


def test_baseline_report__hidden_emitters__integrator_sampler_film_filter_named():
    scene = load_scene(scene_path("hidden_emitters"))
    report = baseline_report(scene, ["--spp 4 instead of the scene's 32 samples per pixel"])
    assert report["integrator"] == "path(max_depth=5, hide_emitters=True)"
    assert report["sampler"] == "IndependentSampler" and report["film"] == "HDRFilm 40x30"
    assert report["filter"].startswith("GaussianFilter")
    text = summary_text({"work_id": "w", "scene": "s", "image": [40, 30], "level": 3,
                         "optimisation": "VS", "tasks": 0, "agents": [], "auction_rounds": 0,
                         "phases_seconds": {}, "total_seconds": 1.0, "per_task": [],
                         "baseline": report})
    assert "integrator path(max_depth=5, hide_emitters=True)" in text
    assert "departure from the scene: --spp 4 instead of the scene's 32" in text


def _row(task: str, state: TaskState, t_est=None) -> BbRow:
    return BbRow(id_work="w", id_task=task, size=10, complexity=0.5, t_est=t_est, state=state)


@pytest.mark.parametrize("rows, phase", [
    ((), "analysis"),
    ((_row("0", TaskState.OPEN), _row("1", TaskState.OPEN, t_est=0.2)), "profiling"),
    ((_row("0", TaskState.ASSIGNED, 0.1), _row("1", TaskState.OPEN, 0.2)), "rendering"),
    ((_row("0", TaskState.DONE, 0.1), _row("1", TaskState.OPEN, 0.2)), "rendering"),
    ((_row("0", TaskState.DONE, 0.1), _row("1", TaskState.DONE, 0.2)), "composing"),
])
def test_phase_of__blackboard_rows__the_works_phase(rows, phase):
    assert phase_of(rows) == phase


def test_progress_text__rendering__phase_time_tasks_wall_and_eta():
    line = progress_text(Progress(phase="rendering", done=4, total=16, elapsed=30.0,
                                    phase_elapsed=8.0), wall=41.0)
    assert line.startswith("rendering    8.0s [#####")
    assert "4/16 tasks" in line and "wall  41.0s" in line and "ETA   24s" in line


def test_progress_text__analysis__no_eta():
    line = progress_text(Progress(phase="analysis", done=0, total=0, elapsed=3.0,
                                    phase_elapsed=3.0), wall=9.5)
    assert line.startswith("analysis     3.0s") and "ETA" not in line


def test_sample_note__half_the_samples__rendered_and_saved_shares():
    from types import SimpleNamespace as NS

    from magarro.agents.master_report import sample_note

    tiles = [NS(spec=NS(spp=64, rect=NS(size=50))), NS(spec=NS(spp=128, rect=NS(size=50)))]
    note = sample_note(1, tiles, 128, 100)
    assert note == ("1 tasks rendered with fewer samples than the baseline's 128: 75% of the "
                    "baseline's samples rendered, 25% saved")


def test_progress_line__not_a_terminal__one_line_per_phase():
    import io

    from magarro.agents.progress_line import ProgressLine

    stream = io.StringIO()
    line = ProgressLine(0.0, stream)
    line.phase("loading the scene")
    for done in (0, 1, 2):
        line.work(Progress(phase="rendering", done=done, total=4, elapsed=1.0,
                             phase_elapsed=1.0))
    line.end()
    shown = stream.getvalue().splitlines()
    assert [s.split()[0] for s in shown] == ["loading", "rendering"]
    assert "\r" not in stream.getvalue()
