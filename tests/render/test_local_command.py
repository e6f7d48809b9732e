"""`magarro render --local` end to end at a tiny size (real Mitsuba, one process), through the
command the CLI loads (`magarro.agents.commands.render`)."""

import argparse
import json

import numpy as np

from magarro.agents.commands import render as commands
from magarro.render.image_io import read_exr


def _parser():
    parser = argparse.ArgumentParser()
    commands.register(parser.add_subparsers(dest="command"))
    return parser


def test_render_local__tiny_cornell__writes_png_exr_json_with_phases_and_error(tmp_path):
    # importance map -> partition -> tiles -> composition -> error against a cached reference
    out = tmp_path / "c.png"
    args = _parser().parse_args(["render", "--local", "cornell", "-o", str(out), "--width", "24", "--height", "24",
                                 "--spp", "8", "--max-depth", "4", "--tasks", "4", "--reference-spp", "32",
                                 "--cache-dir", str(tmp_path / "cache")])
    assert args.run(args) == 0
    report = json.loads(out.with_suffix(".json").read_text())
    assert set(report["phases_seconds"]) >= {"importance_map", "partition", "tiles", "composition"}
    assert np.isfinite(report["error"]["relmse"]) and report["tasks"] == len(report["per_task"])
    image = read_exr(out.with_suffix(".exr"))
    assert image.shape == (24, 24, 3) and np.all(np.isfinite(image))


def test_render_local__missing_scene_file__exit_1_with_the_file_named(tmp_path, capsys):
    args = _parser().parse_args(["render", "--local", str(tmp_path / "x.xml"), "-o", str(tmp_path / "o.png")])
    assert args.run(args) == 1
    assert "x.xml: no such scene file" in capsys.readouterr().err


def test_render_local__scalar_variant_by_env__timed_map_and_image(tmp_path):
    # a fresh process: the variant is chosen once per process (MAGARRO_VARIANT=scalar_rgb)
    import os
    import subprocess
    import sys

    out = tmp_path / "s.png"
    env = dict(os.environ, MAGARRO_VARIANT="scalar_rgb", MAGARRO_CACHE_DIR=str(tmp_path))
    done = subprocess.run([sys.executable, "-m", "magarro.agents.cli", "render", "--local", "cornell", "-o", str(out), "--width", "8",
                           "--height", "8", "--spp", "2", "--tasks", "2", "--no-reference"],
                          env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert json.loads(out.with_suffix(".json").read_text())["variant"] == "scalar_rgb"


def test_render_local__band_seed_min_size__taken_by_every_task(tmp_path):
    # the flags the farm path refuses are the local path's own: each task renders with them
    from magarro.render.tile import task_seed

    out = tmp_path / "b.png"
    args = _parser().parse_args(["render", "--local", "cornell", "-o", str(out), "--width", "16",
                                 "--height", "16", "--spp", "2", "--tasks", "4", "--band", "1",
                                 "--seed", "7", "--min-size", "4", "--no-reference"])
    assert args.run(args) == 0
    tasks = json.loads(out.with_suffix(".json").read_text())["per_task"]
    assert tasks and all(t["band"] == 1 for t in tasks)
    assert [t["seed"] for t in tasks] == [task_seed(7, int(t["task_id"])) for t in tasks]
    assert min(min(t["rect"][2:]) for t in tasks) >= 4
