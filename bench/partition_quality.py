"""How well the importance map predicts render cost, and how well each level balances tasks.

Prints, for the heterogeneous scene: the rank correlation (Spearman) between predicted and
measured per-tile render time on a grid of equal tiles (goal >= 0.8); the slowest/mean task time
at partitioning levels 1, 2, 3 for about 8, 16 and 64 tasks; and the importance map's time as a
fraction of the full render's (goal <= 3%). Every render is warmed up once first (kernel
compilation is cached, docs/measured-facts.md#mitsuba-391-and-drjit-150). Times are this
process's CPU seconds by default (`--clock wall` for wall time): on a shared machine wall times
mostly measure the neighbours.

    .venv/bin/python bench/partition_quality.py --width 160 --height 120 --spp 1024
"""

from __future__ import annotations

import argparse
import time

from scipy.stats import spearmanr

from magarro.render.importance import importance_map
from magarro.render.partition import partition
from magarro.ontology.rectangle import Rectangle
from magarro.render.scene import load_scene
from magarro.scenes import Baseline


CLOCK = time.process_time   # CPU seconds of this process (all drjit threads): robust to others' load


def timed(scene, rect, spp, depth, seed, repeats=1):
    """Seconds of the fastest of `repeats` renders, after one that compiles (or loads) the kernel."""
    scene.render(rect, spp=spp, max_depth=depth, seed=seed)
    best = float("inf")
    for i in range(repeats):
        t0 = CLOCK()
        scene.render(rect, spp=spp, max_depth=depth, seed=seed + 1 + i)
        best = min(best, CLOCK() - t0)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--width", type=int, default=160)
    parser.add_argument("--height", type=int, default=120)
    parser.add_argument("--spp", type=int, default=1024)
    parser.add_argument("--repeats", type=int, default=2, help="measured times are the fastest of this many")
    parser.add_argument("--depth", type=int, default=8)
    parser.add_argument("--grid", type=int, default=8, help="tiles along x for the correlation grid")
    parser.add_argument("--clock", choices=("cpu", "wall"), default="cpu",
                        help="cpu: this process's CPU seconds (default, robust on a shared machine); wall")
    parser.add_argument("--max-tasks", type=int, default=64, help="largest task count of the level table")
    args = parser.parse_args()
    global CLOCK
    CLOCK = time.process_time if args.clock == "cpu" else time.perf_counter
    scene = load_scene("hetero", width=args.width, height=args.height,
                       baseline=Baseline(spp=args.spp, max_depth=args.depth))
    whole = Rectangle(0, 0, scene.width, scene.height)
    full = timed(scene, whole, args.spp, args.depth, 1)
    print(f"scene hetero {scene.width}x{scene.height}, {args.spp} spp, depth {args.depth}, variant {scene.variant}; "
          f"full render {full:.2f} s ({args.clock} clock)")
    maps = {}
    for method in ("paths", "timed"):
        first = importance_map(scene, method=method, seed=3)        # may compile kernels (or load them)
        t0 = CLOCK()
        maps[method] = importance_map(scene, method=method, seed=7)
        spent = CLOCK() - t0
        m = maps[method]
        print(f"importance map [{method}] {spent:.3f} s = {100 * spent / full:.1f}% of the full render "
              f"(goal <= 3%; {m.spp} spp; first map {first.seconds:.2f} s; rank correlation of two maps "
              f"{spearmanr(first.cost.ravel(), m.cost.ravel()).statistic:.2f})")
    imap = maps["paths"]

    gx, gy = args.grid, max(1, round(args.grid * scene.height / scene.width))
    xs = [round(i * scene.width / gx) for i in range(gx + 1)]
    ys = [round(j * scene.height / gy) for j in range(gy + 1)]
    rects = [Rectangle(xs[i], ys[j], xs[i + 1] - xs[i], ys[j + 1] - ys[j]) for j in range(gy) for i in range(gx)]
    measured = [timed(scene, r, args.spp, args.depth, 11 + k, args.repeats) for k, r in enumerate(rects)]
    again = [timed(scene, r, args.spp, args.depth, 31 + k, args.repeats) for k, r in enumerate(rects)]
    print(f"machine noise: rank correlation of two measurements of the same {len(rects)} equal tiles "
          f"{spearmanr(measured, again).statistic:.3f}; measured tile times span {max(measured) / min(measured):.1f}x")
    for method, m in maps.items():
        predicted = [m.predicted_seconds(r) for r in rects]
        rho = spearmanr(predicted, measured).statistic
        print(f"rank correlation predicted [{method}] vs measured per-tile time: {rho:.3f} (goal >= 0.8)")

    print("slowest / mean task time (predicted imbalance in brackets)")
    print("tasks  level 1        level 2        level 3")
    for tasks in [n for n in (8, 16, 64) if n <= args.max_tasks]:
        cells = []
        for level in (1, 2, 3):
            p = partition(imap, level=level, tasks=tasks, min_size=4)
            times = [timed(scene, t.rect, args.spp, args.depth, 100 + int(t.task_id)) for t in p.tasks]
            cells.append(f"{max(times) / (sum(times) / len(times)):5.2f} ({p.imbalance:4.2f}) n={len(p.tasks):<3d}")
        print(f"{tasks:5d}  " + "  ".join(cells))


if __name__ == "__main__":
    main()
