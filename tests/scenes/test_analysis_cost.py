"""A staircase-like scene of 65 bounces is analysed in under 5% of its render time (issue 12)."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import time

import pytest

from magarro.render.scene import load_scene
from tests.scenes.conftest import scene_path

SHARE = 0.05


@pytest.mark.xfail(strict=False, reason="waits for i10's analysis-cost cap (issue 12 item 6): the "
                   "path-count pass grows with the scene's depth (about 2x the render at 65)")
def test_importance_map__staircase_depth_65__under_5_percent_of_the_render(tmp_path):
    scene = load_scene(scene_path("staircase"))
    assert scene.baseline.max_depth == 65
    scene.render(spp=1, max_depth=65)                       # compile first
    started = time.perf_counter()
    scene.render(spp=scene.baseline.spp // 16, max_depth=65)
    render_s = 16 * (time.perf_counter() - started)         # render time is linear in spp
    budget = SHARE * render_s
    # The analysis runs in a child that is killed once over budget: an uncapped pass takes
    # seconds and must not hold the suite's two cores meanwhile.
    code = textwrap.dedent(f"""
        import sys, time
        from magarro.render.importance import importance_map
        from magarro.render.scene import load_scene
        scene = load_scene({str(scene_path("staircase"))!r})
        print("loaded", flush=True)
        started = time.perf_counter()
        importance_map(scene)
        print(time.perf_counter() - started, flush=True)
    """)
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True,
                             env={"MAGARRO_CACHE_DIR": str(tmp_path), "PATH": "/usr/bin:/bin"})
    try:
        assert child.stdout.readline().strip() == "loaded"
        try:
            out, _ = child.communicate(timeout=budget + 1.0)
        except subprocess.TimeoutExpired:
            pytest.fail(f"analysis still running after {budget + 1:.1f}s; the render takes "
                        f"{render_s:.1f}s")
        assert float(out.split()[-1]) <= budget, (out, render_s)
    finally:
        child.kill()
        child.wait()
