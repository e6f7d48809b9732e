"""What a sample costs per block of pixels, and what predicts it (issue 10, c10).

    .venv/bin/python bench/block_costs.py [--scenes hetero cornell] [--parts kernel blocks]
        [--blocks 1200] [--spp 64] [--reference-dir DIR --reference-spp 4096]

Everything runs through the pixel kernel (render/pixel_kernel.render_sums) on one drjit thread,
timed by process CPU time, repeats interleaved, medians of `--repeats` (3).

- kernel: the CPU a sample of whole-image 640x480 passes whose sample maps differ only in
  shape: counts=None against every pixel's count equal (32, 33, 16, 24, 48), and a random block
  map (8x8 blocks, shape log-uniform in [1/4, 4], uncorrelated with cost) rounded to single
  samples and to whole packets (rules/pixel_allocation.block_counts). If the cost a sample
  rises with a random map, it is the kernel's packets, not the pixels.
- blocks: the truth per 8x8 block: `--blocks` blocks drawn at random, each rendered alone at
  `--spp` samples (a multiple of the packet; the times kept in REFERENCE_DIR for
  `--retime` to redo), less the fixed cost of a call (a 1-pixel render
  of the same samples, timed between them). Then each candidate predictor of the cost of a
  block: the Master's today (the task's map density, uniform within each of 16 tasks), the
  Analyst's map per block, the map with 16x its lanes, the map blurred over 3x3 blocks, the
  map shrunk halfway to its task's mean, 16 paths a pixel (one packet) at the map's lanes
  by their mean or by their dearest (render/path_cost's reduce="max"): its Spearman rank correlation with the truth, and
  the figures of a sqrt(v / c) plan (rules/pixel_allocation.block_shape over those blocks, v
  from the reference's halves, c the candidate's, calibrated so that its uniform cost is the
  truth's): its true cost / its predicted cost, and its error x true cost against the plan
  made with the true costs (1 is the best a cost estimate can do); and the map's costs with
  shapes sqrt(v / c^a), a < 1 (rules/pixel_allocation's cost_weight: figures with all of c).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

BLOCK = 8


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", nargs="+", default=["hetero", "cornell"])
    parser.add_argument("--parts", nargs="+", default=["kernel", "blocks"],
                        choices=["kernel", "blocks"])
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--max-depth", type=int, default=8)
    parser.add_argument("--spp", type=int, default=64, help="samples a pixel of a timed block")
    parser.add_argument("--blocks", type=int, default=1200, help="8x8 blocks timed")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--reference-dir", type=Path, default=Path("/tmp/magarro-pixel-allocation"))
    parser.add_argument("--reference-spp", type=int, default=4096)
    parser.add_argument("--retime", action="store_true",
                        help="time the blocks again (else reuse REFERENCE_DIR/block-times-*.npz)")
    args = parser.parse_args()
    if args.repeats < 1 or args.blocks < 2 or args.spp < 2:
        parser.error("--repeats >= 1, --blocks >= 2 and --spp >= 2")
    import drjit as dr

    from magarro.render.scene import load_scene
    from magarro.render.variant import select_variant
    from magarro.scenes import Baseline

    select_variant(None)
    dr.set_thread_count(1)
    print(f"load average {' '.join(f'{x:.2f}' for x in __import__('os').getloadavg())}")
    for name in args.scenes:
        scene = load_scene(name, width=args.width, height=args.height,
                           baseline=Baseline(spp=256, max_depth=args.max_depth))
        if "kernel" in args.parts:
            _kernel(scene, name, args)
        if "blocks" in args.parts:
            _blocks(scene, name, args)
    print(f"load average {' '.join(f'{x:.2f}' for x in __import__('os').getloadavg())}")


def _render(scene, rects, spp, seed, depth, counts=None) -> float:
    c0 = time.process_time()
    scene.render_sums(rects, spp=spp, seed=seed, max_depth=depth, rr_depth=scene.baseline.rr_depth,
                      weight=1.0 / spp if counts is not None else 1.0, counts=counts)
    return time.process_time() - c0


def _kernel(scene, name, args) -> None:
    from magarro.ontology.rectangle import Rectangle
    from magarro.rules.pixel_allocation import block_counts

    w, h, depth = scene.width, scene.height, args.max_depth
    whole = [Rectangle(0, 0, w, h)]
    rng = np.random.default_rng(1)
    rows, cols = -(-h // BLOCK), -(-w // BLOCK)
    shape = np.exp(rng.uniform(np.log(0.25), np.log(4.0), size=(rows, cols)))
    shape /= shape.mean()

    def pixels(blocks):
        return np.kron(blocks, np.ones((BLOCK, BLOCK), dtype=np.int64))[:h, :w].ravel()

    # 32 samples a pixel keeps a pass one launch (2^24 lanes) at 640x480 and its halves whole
    # packets; the random map's mean is 64 (block_counts' packets from a mean of 64).
    maps = {"counts=None, 32": None}
    for n in (32, 33, 16, 24, 48):
        maps[f"all {n}"] = np.full(w * h, n, dtype=np.int64)
    maps["random blocks, any count"] = pixels(block_counts(shape, 48, packet=1))
    maps["random blocks, whole packets"] = pixels(block_counts(shape, 48))
    for counts in maps.values():                  # compile every kernel before timing
        _render(scene, whole, 32, 0, depth, counts)
    times = {k: [] for k in maps}
    for r in range(args.repeats):
        for key, counts in maps.items():
            samples = 32 * w * h if counts is None else int(counts.sum())
            times[key].append(_render(scene, whole, 32, 10 + r, depth, counts) / samples * 1e9)
    base = float(np.median(times["counts=None, 32"]))
    print(f"\n{name} {w}x{h}, depth {depth}, 1 thread: CPU ns a sample (medians of {args.repeats})")
    print("| sample map | mean spp | ns a sample | / counts=None | repeats |")
    print("|---|---|---|---|---|")
    for key, counts in maps.items():
        mean = 32.0 if counts is None else float(counts.mean())
        med = float(np.median(times[key]))
        print(f"| {key} | {mean:.1f} | {med:.0f} | {med / base:.3f} | "
              f"{' '.join(f'{t:.0f}' for t in times[key])} |", flush=True)


def _blocks(scene, name, args) -> None:
    from magarro.agents.sample_plan import _blur_blocks, pixel_variance
    from magarro.ontology.rectangle import Rectangle
    from magarro.render.importance import ANALYSIS_LANES, _upsample, analysis_map, importance_map
    from magarro.render.partition import partition
    from magarro.render.sample_map import pooled

    w, h, depth, spp = scene.width, scene.height, args.max_depth, args.spp
    whole = Rectangle(0, 0, w, h)
    rows, cols = -(-h // BLOCK), -(-w // BLOCK)
    rng = np.random.default_rng(7)
    chosen = np.sort(rng.choice(rows * cols, size=min(args.blocks, rows * cols), replace=False))
    rects = [Rectangle(int(i % cols) * BLOCK, int(i // cols) * BLOCK,
                       min(BLOCK, w - int(i % cols) * BLOCK), min(BLOCK, h - int(i // cols) * BLOCK))
             for i in chosen]
    probe = [Rectangle(w // 2, h // 2, 1, 1)]
    cache = args.reference_dir / (f"block-times-{name}-{w}x{h}-{spp}-d{depth}-{len(rects)}"
                                  f"x{args.repeats}.npz")
    t0 = time.perf_counter()
    if cache.is_file() and not args.retime:     # the times, to weigh new predictors on them
        saved = np.load(cache)
        seconds, fixed = saved["seconds"], list(saved["fixed"])
    else:
        seconds, fixed = _time_blocks(scene, rects, probe, spp, depth, args.repeats, rng)
        np.savez(cache, seconds=seconds, fixed=np.array(fixed))
    call = float(np.median(fixed))
    truth = np.maximum(np.median(seconds, axis=0) - call, 1e-6) / (spp * np.array(
        [r.size for r in rects]))
    spread = np.median(np.abs(seconds - np.median(seconds, axis=0)), axis=0) / np.median(seconds, axis=0)
    print(f"\n{name}: {len(rects)} blocks of {BLOCK}x{BLOCK} at {spp} spp, {args.repeats} repeats "
          f"({time.perf_counter() - t0:.0f} s): a call's fixed CPU {call * 1e3:.2f} ms; "
          f"a block's median {np.median(np.median(seconds, axis=0)) * 1e3:.2f} ms, "
          f"repeats within {np.median(spread):.1%} of their median (median over blocks); "
          f"ns a sample: median {np.median(truth) * 1e9:.0f}, 10-90% "
          f"{np.percentile(truth, 10) * 1e9:.0f}-{np.percentile(truth, 90) * 1e9:.0f}", flush=True)

    def per_block(pixel_values):
        grid, _ = pooled(pixel_values, whole, BLOCK)
        return grid.ravel()[chosen], grid

    c0 = time.process_time()
    imap = analysis_map(scene)
    map_cpu = time.process_time() - c0
    c0 = time.process_time()
    dense = importance_map(scene, method="paths", calibrate=False, max_lanes=16 * ANALYSIS_LANES)
    dense_cpu = time.process_time() - c0
    packet = {}
    for reduce in ("mean", "max"):     # 16 paths a pixel (one packet) at the map's lanes
        c0 = time.process_time()
        scale = (ANALYSIS_LANES / (16 * w * h)) ** 0.5
        low = scene.path_counts(round(w * scale), round(h * scale), spp=16, max_depth=depth,
                                reduce=reduce).cost()
        packet[reduce] = (_upsample(low, w, h), time.process_time() - c0)
    tasks = [t.rect for t in partition(imap, level=3, tasks=16).tasks]
    task_of = np.zeros((h, w), dtype=np.int64)
    for k, t in enumerate(tasks):
        task_of[t.slices] = k
    map_px = np.maximum(imap.cost, 1e-12)
    task_mean = np.zeros_like(map_px)
    for k, t in enumerate(tasks):
        task_mean[t.slices] = map_px[t.slices].mean()
    map_b, map_grid = per_block(map_px)
    blurred = _blur_blocks(map_grid, np.ones_like(map_grid)).ravel()[chosen]
    candidates = {
        "task's map density (main)": per_block(task_mean)[0],
        "map per block": map_b,
        "map, 16x lanes": per_block(np.maximum(dense.cost, 1e-12))[0],
        "map blurred 3x3": blurred,
        "16 paths a pixel, mean": per_block(np.maximum(packet["mean"][0], 1e-12))[0],
        "16 paths a pixel, dearest (a packet's)": per_block(np.maximum(packet["max"][0], 1e-12))[0],
        "map halfway to its task's": 0.5 * map_b + 0.5 * per_block(task_mean)[0],
    }
    ref = np.load(args.reference_dir
                  / f"ref8-{name}-{w}x{h}-{args.reference_spp}-d{depth}.npy")
    variance = per_block(pixel_variance(ref, args.reference_spp))[0]
    pixels = np.array([float(r.size) for r in rects])
    best = _plan(variance, truth, truth, pixels)
    print(f"{name}: the map {map_cpu:.2f} CPU s, 16x lanes {dense_cpu:.2f} CPU s, 16 paths a "
          f"pixel {packet['mean'][1]:.2f} / {packet['max'][1]:.2f} CPU s; a plan with the "
          f"true costs: error x cost {best[1]:.4g}")
    print("| cost per block from | Spearman with the truth | plan's true / predicted cost "
          "| error x true cost / true costs' plan |")
    print("|---|---|---|---|")
    from scipy.stats import spearmanr

    rows = [(label, guess, 1.0) for label, guess in candidates.items()]
    rows += [(f"map per block, shape by c^{a}", map_b, a) for a in (0.0, 0.25, 0.5, 0.75)]
    rows += [(f"map blurred 3x3, shape by c^{a}", blurred, a) for a in (0.5,)]
    rows += [(f"task's map density, shape by c^{a}", candidates["task's map density (main)"], a)
             for a in (0.0,)]
    for label, guess, weight in rows:
        ratio, product = _plan(variance, guess, truth, pixels, weight)
        print(f"| {label} | {spearmanr(guess, truth)[0]:.3f} | {ratio:.3f} | "
              f"{product / best[1]:.3f} |", flush=True)


def _time_blocks(scene, rects, probe, spp, depth, repeats, rng):
    """CPU seconds of each block rendered alone (repeats, blocks), in a new random order each
    repeat, and of the 1-pixel probe every 50 blocks (a call's fixed cost)."""
    _render(scene, rects[:1], spp, 0, depth)
    _render(scene, probe, spp, 0, depth)
    seconds = np.zeros((repeats, len(rects)))
    fixed = []
    for r in range(repeats):
        order = rng.permutation(len(rects))
        for k, i in enumerate(order):
            seconds[r, i] = _render(scene, [rects[i]], spp, 100 * r + int(i), depth)
            if k % 50 == 0:
                fixed.append(_render(scene, probe, spp, 100 * r + k, depth))
    return seconds, fixed


def _plan(variance, guess, truth, pixels, weight=1.0):
    """(true / predicted cost, error x true cost) of the sqrt(v / c) shape made with `guess`,
    scaled so that its uniform cost is the truth's (the pilots calibrate the map so)."""
    from magarro.rules.pixel_allocation import block_shape

    c = guess * (pixels * truth).sum() / (pixels * guess).sum()
    s = block_shape(variance, c, pixels, cost_weight=weight)
    true_cost = float((pixels * truth * s.shape).sum())
    predicted = float((pixels * c * s.shape).sum())
    error = float((pixels * variance / s.shape).sum())
    return true_cost / predicted, error * true_cost


if __name__ == "__main__":
    main()
