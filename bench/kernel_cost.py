"""The pixel kernel's cost a sample against plain Mitsuba's (issue 10).

    .venv/bin/python bench/kernel_cost.py [--scenes hetero cornell] [--spp 32 256]
        [--threads 1 2] [--repeats 3] [--width 640 --height 480] [--before OLD_pixel_kernel.py]

Per scene, thread count and samples per pixel, in one process, interleaved, `repeats` times
(medians; process CPU seconds, all threads, beside wall seconds):

- plain: `mi.render` of the whole image (scene loaded, kernel compiled beforehand);
- uniform: `render_sums` of the whole image at the same samples;
- map=: a sample map of equal counts (every pixel `spp`: the map's kernel and lane layout);
- map: a map of 8x8 blocks with counts 2..8x, random per block with mean `spp` (the spread
  of the Master's maps, uncorrelated with the pixels' cost, so a sample costs what it costs
  uniformly unless the layout costs more);
- tasks: a 16-task partition of the Analyst's map (level 3) rendered task by task as an agent
  does (`render_sums` of the task's rectangle, its sums to .npy), against uniform (one
  full-image render): the issue's "rendered cost of all tasks together at most 1.05x".

Each line gives CPU s, wall s and the CPU a sample over plain's; then the numpy side of a map
render (launch plan, lane array, weight table: single-threaded while drjit waits) and the
launches. `--before` renders the same with another checkout's render/pixel_kernel.py file
(e.g. `git show main:render/pixel_kernel.py > /tmp/before.py`), interleaved with the rest.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np


def _timed(fn):
    cpu, wall = time.process_time(), time.perf_counter()
    fn()
    return time.process_time() - cpu, time.perf_counter() - wall


def _module(path: Path):
    spec = importlib.util.spec_from_file_location("before_pixel_kernel", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module            # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def random_block_map(width: int, height: int, spp: int, seed: int = 3) -> np.ndarray:
    """Counts per pixel (row by row) of 8x8 blocks, 2..8x spread, mean about `spp`, >= 2."""
    rng = np.random.default_rng(seed)
    blocks = rng.uniform(1.0, 8.0, size=(-(-height // 8), -(-width // 8)))
    per_pixel = np.repeat(np.repeat(blocks, 8, axis=0), 8, axis=1)[:height, :width].ravel()
    return np.maximum(2, np.round(per_pixel * spp / per_pixel.mean())).astype(np.int64)


def _variants(scene, spp, before, tasks):
    from magarro.ontology.rectangle import Rectangle
    from magarro.render import pixel_kernel

    w, h = scene.width, scene.height
    whole = [Rectangle(0, 0, w, h)]
    depth, rr = scene.baseline.max_depth, scene.baseline.rr_depth
    equal = np.full(w * h, spp, dtype=np.int64)
    spread = random_block_map(w, h, spp)

    def kernel(module, counts=None):
        return lambda seed: module.render_sums(scene, whole, spp=spp, seed=seed, max_depth=depth,
                                               rr_depth=rr, counts=counts)

    def task_by_task(seed):
        for i, rect in enumerate(tasks):
            sums = pixel_kernel.render_sums(scene, [rect], spp=spp, seed=seed * 100 + i,
                                            max_depth=depth, rr_depth=rr)
            sums.to_npy()

    variants = {
        "plain": (lambda seed: scene.render(spp=spp, max_depth=depth, seed=seed), w * h * spp),
        "uniform": (kernel(pixel_kernel), w * h * spp),
        "map=": (kernel(pixel_kernel, equal), int(equal.sum())),
        "map": (kernel(pixel_kernel, spread), int(spread.sum())),
        "tasks": (task_by_task, w * h * spp),
    }
    if before is not None:
        variants["before uniform"] = (kernel(before), w * h * spp)
        variants["before map="] = (kernel(before, equal), int(equal.sum()))
        variants["before map"] = (kernel(before, spread), int(spread.sum()))
    return variants, spread


def _numpy_side(scene, counts, spp) -> tuple[float, int]:
    """CPU s of a whole-image map render's numpy work (lane arrays, weight table), launches."""
    from magarro.ontology.rectangle import Rectangle
    from magarro.render import pixel_kernel as pk

    whole = Rectangle(0, 0, scene.width, scene.height)
    cpu = time.process_time()
    table = pk.pixel_table([whole], scene.width)
    launches = pk._map_launches(table, counts, pk.MAX_LANES, scene.width)
    pk._weight_table(table, counts, float(spp), whole, scene.width)
    return time.process_time() - cpu, len(launches)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", nargs="+", default=["hetero", "cornell"])
    parser.add_argument("--spp", nargs="+", type=int, default=[32, 256])
    parser.add_argument("--threads", nargs="+", type=int, default=[1, 2])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--only", nargs="+", default=None,
                        help="variants to run (plain is always run): uniform map= map tasks")
    parser.add_argument("--before", type=Path, default=None,
                        help="another checkout's render/pixel_kernel.py, rendered alongside")
    args = parser.parse_args()

    import drjit as dr

    from magarro.render.importance import analysis_map
    from magarro.render.partition import partition
    from magarro.render.scene import load_scene
    from magarro.render.variant import select_variant
    from magarro.scenes import Baseline

    print(f"variant {select_variant()}, {args.width}x{args.height}, repeats {args.repeats}, "
          f"load average {os.getloadavg()[0]:.1f}", flush=True)
    before = _module(args.before) if args.before else None
    for name in args.scenes:
        scene = load_scene(name, width=args.width, height=args.height,
                           baseline=Baseline(spp=max(args.spp), max_depth=8))
        tasks = [t.rect for t in partition(analysis_map(scene), level=3, tasks=16).tasks]
        for threads in args.threads:
            dr.set_thread_count(threads)
            for spp in args.spp:
                variants, spread = _variants(scene, spp, before, tasks)
                if args.only:
                    variants = {k: v for k, v in variants.items()
                                if k == "plain" or k.removeprefix("before ") in args.only}
                for fn, _ in variants.values():      # compile, warm: not timed
                    fn(0)
                runs = {k: [] for k in variants}
                for repeat in range(args.repeats):
                    for key, (fn, _) in variants.items():
                        runs[key].append(_timed(lambda: fn(repeat + 1)))
                plain_cpu = statistics.median(c for c, _ in runs["plain"])
                plain_per = plain_cpu / variants["plain"][1]
                print(f"{name} {threads} thread(s) {spp} spp (load average "
                      f"{os.getloadavg()[0]:.1f}):", flush=True)
                for key, (_, samples) in variants.items():
                    cpu = statistics.median(c for c, _ in runs[key])
                    wall = statistics.median(w for _, w in runs[key])
                    print(f"  {key:15s} CPU {cpu:7.2f} s  wall {wall:7.2f} s  CPU a sample / "
                          f"plain's {cpu / samples / plain_per:.3f}  (CPU "
                          f"{' '.join(f'{c:.2f}' for c, _ in runs[key])})", flush=True)
                if "tasks" in runs and "uniform" in runs:
                    ratio = (statistics.median(c for c, _ in runs["tasks"])
                             / statistics.median(c for c, _ in runs["uniform"]))
                    print(f"  16 tasks over one full-image render (CPU): {ratio:.3f}")
                numpy_cpu, launches = _numpy_side(scene, spread, spp)
                print(f"  map: numpy side {numpy_cpu:.3f} CPU s "
                      f"({numpy_cpu / max(plain_cpu, 1e-9):.1%} of plain's render), "
                      f"{launches} launch(es)", flush=True)


if __name__ == "__main__":
    main()
