"""The Analyst's share of a render on a deep scene: the staircase-like test scene (max_depth 65).

The Analyst's map (render/importance.analysis_map) is a fixed-size path-count pass with its depth
capped, so its cost does not grow with the scene's depth (tests/render/test_importance.py checks
that depth 65 traces what depth 8 traces). What stays is a fixed cost (tracing and building its
kernels), which matters only against the render it precedes: this prints both, interleaved, at
the scene's own samples and a chosen image size, medians of `--repeats`.

    .venv/bin/python bench/analysis_cost.py                  # 640x360, the scene's 256 spp
    .venv/bin/python bench/analysis_cost.py --width 128 --height 96   # the test scene's own size

The render time is measured on 1/16 of the samples (after a compile pass) and scaled by 16:
render time is linear in spp. Last line: `analysis share X.X%` (goal: under 5%).
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

SCENE = Path(__file__).resolve().parents[1] / "tests" / "scenes" / "data" / "staircase" / "scene.xml"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=360)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()

    from magarro.render.importance import analysis_map
    from magarro.render.scene import load_scene

    scene = load_scene(SCENE, width=args.width, height=args.height)
    depth, spp = scene.baseline.max_depth, scene.baseline.spp
    print(f"{SCENE.parent.name}: {scene.width}x{scene.height}, {spp} spp, max_depth {depth}, "
          f"variant {scene.variant}")
    scene.render(spp=1, max_depth=depth)   # compile the render kernel
    started = time.perf_counter()
    analysis_map(scene)                    # the first analysis of this process builds its kernels
    cold = time.perf_counter() - started   # (drjit's disk cache may serve them from a past run)
    analysis, render = [], []
    for repeat in range(args.repeats):
        started = time.perf_counter()
        analysis_map(scene)
        analysis.append(time.perf_counter() - started)
        started = time.perf_counter()
        scene.render(spp=max(1, spp // 16), max_depth=depth, seed=repeat + 1)
        render.append(16 * (time.perf_counter() - started))
        print(f"repeat {repeat}: analysis {analysis[-1]:.2f} s, render {render[-1]:.1f} s")
    a, r = statistics.median(analysis), statistics.median(render)
    print(f"analysis {a:.2f} s warm, {cold:.2f} s first in this process; render {r:.1f} s (medians)")
    print(f"analysis share {100 * max(a, cold) / r:.1f}%  (the first analysis against one render)")


if __name__ == "__main__":
    main()
