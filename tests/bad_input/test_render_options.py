"""Issue 11, item 18: every numeric option, the image size against memory and the output
extension are checked before anything starts: refused in under 5 s, exit 2, one message naming
the option, the value and the limit, and no run folder (no platform, no agent process)."""

from __future__ import annotations

import argparse
import subprocess
import sys
import time

import pytest

from magarro.agents.render_options import (
    AGENT_BYTES, OptionError, check_render, check_serve, output_paths,
)

GIB = 2**30


def magarro(*args, cwd):
    started = time.monotonic()
    run = subprocess.run([sys.executable, "-m", "magarro.agents.cli", *args], cwd=cwd,
                         capture_output=True, text=True, timeout=30)
    return run, time.monotonic() - started


@pytest.mark.parametrize("options, expected", [
    (["--agents", "0"], "--agents 0: at least 1"),
    (["--agents", "1000"], "--agents 1000: at most"),
    (["--spp", "0"], "--spp 0: expected a whole number from 1 to 1048576"),
    (["--tasks", "0"], "--tasks 0: expected a whole number from 1 to 256"),
    (["--width", "0"], "--width 0: expected a whole number from 1 to 65536"),
    (["--timeout", "-1"], "--timeout -1.0: expected a positive number of seconds"),
    (["--width", "60000", "--height", "60000"], "3,600,000,000 pixels need about 214.6 GiB"),
    (["--max-depth", "0"], "--max-depth 0: expected 1 to 1024, or -1"),
    (["-o", "x.jpg"], "-o x.jpg: MAgarRO writes PNG (sRGB) and EXR (linear) images"),
    (["--require-tag", "gpu"], "--require-tag gpu: needs --xmpp"),
    (["--band", "3"], "--band 3: only with --local; through the agents each task's band is "
                      "chosen by the work's rules"),
    (["--xmpp", "localhost:1", "--detach", "--seed", "5"], "--seed 5: only with --local"),
])
def test_render__bad_option__refused_in_seconds_naming_it_before_any_process(tmp_path, options,
                                                                             expected):
    run, seconds = magarro("render", "hetero", "-o", "out.png", *options, cwd=tmp_path)
    assert run.returncode == 2, run.stderr
    assert expected in run.stderr
    assert run.stderr.startswith("magarro render: ") and "Traceback" not in run.stderr
    assert seconds < 5
    assert not (tmp_path / "runs").exists()      # no platform was started


def test_serve__too_many_agents__refused_with_the_machine_figures(tmp_path):
    run, seconds = magarro("serve", "--agents", "1000", cwd=tmp_path)
    assert run.returncode == 2 and seconds < 5
    assert "--agents 1000: at most" in run.stderr and "cores" in run.stderr
    assert "GiB available" in run.stderr and not (tmp_path / "runs").exists()


def _args(**overrides) -> argparse.Namespace:
    values = dict(agents=None, threads=None, xmpp=None, width=None, height=None, spp=None,
                  max_depth=None, tasks=16, min_size=None, band=None, reference_spp=None, timeout=60.0,
                  rules=None, reference=None, output="out.png", state=None)
    values.update(overrides)
    return argparse.Namespace(**values)


def test_check_render__agents_beyond_memory__refused_with_the_figure(tmp_path):
    # 2 GiB available holds 5 agent processes of about 0.4 GiB, whatever the cores
    with pytest.raises(OptionError) as error:
        check_render(_args(agents=6, output=tmp_path / "o.png"), memory=2 * GIB, cores=64)
    assert f"at most {2 * GIB // AGENT_BYTES}" in str(error.value)
    assert "2.0 GiB available" in str(error.value)
    check_render(_args(agents=5, output=tmp_path / "o.png"), memory=2 * GIB, cores=64)


def test_check_render__with_xmpp__zero_agents_allowed(tmp_path):
    # --xmpp: the served farm's agents render; starting none here is the default
    check_render(_args(agents=0, xmpp="localhost:5222", output=tmp_path / "o.png"))


def test_check_render__every_problem_at_once__one_line_each(tmp_path):
    with pytest.raises(OptionError) as error:
        check_render(_args(spp=0, tasks=0, width=-3, output=tmp_path / "o.gif"))
    assert len(error.value.problems) == 4


def test_check_render__samples_beyond_mitsubas_wavefront__refused(tmp_path):
    with pytest.raises(OptionError, match="Mitsuba's limit is 4,294,967,296"):
        check_render(_args(width=4096, height=4096, spp=1 << 20, output=tmp_path / "o.png"))


def test_check_render__missing_rules_file__named(tmp_path):
    with pytest.raises(OptionError, match="--rules .*nope.rules: no such file"):
        check_render(_args(rules=tmp_path / "nope.rules", output=tmp_path / "o.png"))


@pytest.mark.parametrize("name", ["x.png", "x.exr", "x.PNG"])
def test_output_paths__png_or_exr__both_written_side_by_side(tmp_path, name):
    check_render(_args(output=tmp_path / name))
    png, exr = output_paths(tmp_path / name)
    assert (png.suffix.lower(), exr.suffix) == (".png", ".exr") and png.stem == exr.stem == "x"


def test_check_serve__bad_state_folder__named(tmp_path):
    (tmp_path / "file").write_text("")
    with pytest.raises(OptionError, match="--state .*: .*file is not a folder"):
        check_serve(argparse.Namespace(agents=0, threads=None, rules=None,
                                       state=tmp_path / "file" / "state"))


def test_check_render__local_only_flags__refused_through_the_agents_taken_with_local(tmp_path):
    # --band, --seed, --min-size would be ignored by the farm: refused there, all at once
    given = dict(band=3, seed=5, min_size=4, output=tmp_path / "o.png")
    with pytest.raises(OptionError) as error:
        check_render(_args(**given))
    band, seed, min_size = error.value.problems
    assert band.startswith("--band 3: only with --local") and "rules" in band
    assert seed.startswith("--seed 5: only with --local") and "the Master gives each" in seed
    assert min_size.startswith("--min-size 4: only with --local") and "the Analyst" in min_size
    check_render(_args(local=True, **given))
