"""Where Russian roulette should start: efficiency of candidate rr depths against a reference.

    .venv/bin/python bench/roulette.py --reference-dir DIR [--scenes hetero cornell]
        [--depths hetero=5,6,7,9 cornell=3,5,9] [--spp 64] [--repeats 3] [--probe]

Roulette is unbiased: where it starts changes only the variance of a sample and its cost, so
the figure of merit is relMSE x CPU seconds (lower is better; at equal time the error ratio).
Per scene, one thread, the whole image at `--spp` uniform samples through the pixel kernel
(render_sums), the candidates interleaved round by round (A B C, A B C, ...: the machine's
drift hits all alike), each round with its own seed shared by all candidates (common random
numbers). relMSE is against the 4096-spp reference (DIR/ref8-SCENE-WxH-SPP-dMAXDEPTH.npy, the
render/sample_sums layout) less the reference's own estimated error; the halves' estimate
(render/sample_sums.estimated_relmse) is printed beside it, the figure a probe can read without
a reference. Printed: medians over rounds, and each candidate's ratio to the scene's own
rr_depth (5) per round, then its median.

Beside the timed CPU ratio it prints the ratio of the path-count tracer's ray queries
(render/roulette.path_cost, what the probe takes as the cost): whether it predicts the timing.

`--probe` also runs the Analyst's probe (render/roulette.probe) `--repeats` times per scene, one
seed each, and prints its figures, its choice and its CPU and wall time (the first call
compiles the candidates' kernels in this process): the probe's noise is the spread of its
ratios.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _depths(text: list[str]) -> dict[str, tuple[int, ...]]:
    out = {}
    for item in text:
        name, _, values = item.partition("=")
        out[name] = tuple(int(v) for v in values.split(","))
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", nargs="+", default=["hetero", "cornell"])
    parser.add_argument("--depths", nargs="+", default=["hetero=5,6,7,9", "cornell=3,5,9"])
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--spp", type=int, default=64)
    parser.add_argument("--max-depth", type=int, default=8)
    parser.add_argument("--reference-spp", type=int, default=4096)
    parser.add_argument("--reference-dir", type=Path, required=True)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--probe", action="store_true")
    parser.add_argument("--no-full", action="store_true", help="only the probe")
    args = parser.parse_args()

    import drjit as dr

    from magarro.ontology.rectangle import Rectangle
    from magarro.render.metrics import relmse
    from magarro.render.sample_sums import estimated_relmse, resolve
    from magarro.render.scene import load_scene
    from magarro.scenes import Baseline

    dr.set_thread_count(1)
    depths = _depths(args.depths)
    print(f"load average {os.getloadavg()}", flush=True)
    for name in args.scenes:
        scene = load_scene(name, width=args.width, height=args.height,
                           baseline=Baseline(spp=args.spp, max_depth=args.max_depth))
        own = scene.baseline.rr_depth
        candidates = depths.get(name, (own, args.max_depth + 1))
        whole = [Rectangle(0, 0, args.width, args.height)]
        if not args.no_full:
            path = args.reference_dir / (f"ref8-{name}-{args.width}x{args.height}-"
                                         f"{args.reference_spp}-d{args.max_depth}.npy")
            ref_data = np.load(path)
            reference, ref_error = resolve(ref_data), estimated_relmse(ref_data)
            for rr in candidates:   # compile each candidate's uniform kernel: not timed
                scene.render_sums(whole, spp=2, seed=0, max_depth=args.max_depth, rr_depth=rr)
            rows: dict[int, list[tuple[float, float, float, float]]] = {rr: [] for rr in candidates}
            for rep in range(args.repeats):
                for rr in candidates:
                    cpu, wall = time.process_time(), time.perf_counter()
                    sums = scene.render_sums(whole, spp=args.spp, seed=1000 + rep,
                                             max_depth=args.max_depth, rr_depth=rr)
                    cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
                    err = relmse(reference, resolve(sums.data)) - ref_error
                    rows[rr].append((err, estimated_relmse(sums.data), cpu, wall))
                    print(f"{name} round {rep} rr {rr}: relMSE {err:.6f} (halves "
                          f"{rows[rr][-1][1]:.6f}) cpu {cpu:.2f}s wall {wall:.2f}s load "
                          f"{os.getloadavg()[0]:.2f}", flush=True)
            base = rows[own] if own in rows else rows[candidates[0]]
            from magarro.render.roulette import path_cost
            counted = {rr: path_cost(scene, args.max_depth, rr) for rr in candidates}
            base_rr = own if own in rows else candidates[0]
            for rr, values in rows.items():
                eff = [e * c / (be * bc) for (e, _, c, _), (be, _, bc, _) in zip(values, base)]
                eff_h = [h * c / (bh * bc) for (_, h, c, _), (_, bh, bc, _) in zip(values, base)]
                cost = [c / bc for (_, _, c, _), (_, _, bc, _) in zip(values, base)]
                var = [e / be for (e, _, _, _), (be, _, _, _) in zip(values, base)]
                print(f"{name} rr_depth {rr}: median relMSE {statistics.median(v[0] for v in values):.6f} "
                      f"halves {statistics.median(v[1] for v in values):.6f} CPU "
                      f"{statistics.median(v[2] for v in values):.2f}s | over rr {own}: relMSE "
                      f"{statistics.median(var):.3f} CPU {statistics.median(cost):.3f} relMSE x CPU "
                      f"{statistics.median(eff):.3f} (rounds {', '.join(f'{x:.3f}' for x in eff)}; "
                      f"halves' {statistics.median(eff_h):.3f}); ray queries "
                      f"{counted[rr] / counted[base_rr]:.3f} (render/roulette.path_cost)",
                      flush=True)
        if args.probe:
            from magarro.render.roulette import probe
            from magarro.rules.roulette import RouletteFigures, candidates, choose

            candidates_p = None
            for rep in range(args.repeats):
                cpu, wall = time.process_time(), time.perf_counter()
                figures = probe(scene, candidates(own, args.max_depth), max_depth=args.max_depth,
                                seed=rep)
                cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
                choice = choose([RouletteFigures(rr_depth=f.rr_depth, variance=f.variance,
                                                 cost=f.cost) for f in figures], own=own)
                candidates_p = [f.rr_depth for f in figures]
                print(f"{name} probe {rep}: " + "; ".join(
                    f"rr {f.rr_depth}: variance {f.variance:.4g} cost {f.cost:.4g}"
                    for f in figures) + f" -> rr {choice.rr_depth} ({choice.why}) cpu {cpu:.2f}s "
                    f"wall {wall:.2f}s load {os.getloadavg()[0]:.2f}", flush=True)
            print(f"{name} probe candidates {candidates_p}", flush=True)
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    raise SystemExit(main())
