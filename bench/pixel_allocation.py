"""Where samples pay, per pixel: uniform against per-task and per-block sqrt(V/C) at equal cost.

    .venv/bin/python bench/pixel_allocation.py [--scenes hetero cornell] [--spp 256]
        [--reference-dir DIR]     # reuses ref8-SCENE-WxH-SPP-dD.npy sums (bench/equal_time's)

At 640x480, against a reference of 4x the samples (its own error, from its halves, taken off
every figure), each scene is rendered with the same predicted cost as uniform `--spp`:

- uniform: `--spp` samples per pixel;
- task: the pilot (2%) then per task spp_i ~ sqrt(V_i / C_i) (rules/sample_allocation: today);
- block: the pilot, then per block of 8x8 pixels n_b ~ sqrt(v_b / c_b^w) (rules/
  pixel_allocation, w its SHAPE_COST_WEIGHT), c from the Analyst's cost map of the task
  (render/block_cost: the default); block-flat: c uniform within a task (the task's map
  cost: before);
- block-wA: the cost map, the shape sqrt(v_b / c_b^A) (rules/pixel_allocation's cost_weight);
- "any count": each block's count rounded alone (before), not by whole packets of 32 samples a
  pixel (rules/pixel_allocation.block_counts: the kernel's cheap case);
- round: a first uniform round of `--first` (16%) instead of the pilot, then the blocks;
- block, the reference's variance: the blocks' variances from the reference's own halves (4x
  the samples): what the allocation could gain with good variances (a bound, not a method).

The block variants use the Master's code (agents/sample_plan.task_shape: pooled, blurred).

Every pass is combined with one scalar per pass (agents/master_composition.pass_scales). It
prints relMSE, samples and the process CPU seconds of each against uniform's, and
relMSE x CPU seconds against uniform's (the load-independent figure: lower is better).
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np


def _cpu() -> float:
    return time.process_time()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", nargs="+", default=["hetero", "cornell"])
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--spp", type=int, default=256)
    parser.add_argument("--pilot", type=float, default=0.02)
    parser.add_argument("--first", type=float, default=0.16)
    parser.add_argument("--max-depth", type=int, default=8)
    parser.add_argument("--variants", nargs="+", default=[
        "task-1", "task", "block-flat-1", "block-flat", "block-1", "block", "oracle", "block4"])
    parser.add_argument("--reference-dir", type=Path, default=Path("/tmp/magarro-pixel-allocation"))
    parser.add_argument("--reference-spp", type=int, default=0,
                        help="samples of the reference (default 4x --spp)")
    args = parser.parse_args()
    from magarro.render.variant import select_variant

    select_variant(None)
    for name in args.scenes:
        _scene(name, args)


def _reference(scene, name, args):
    from magarro.ontology.rectangle import Rectangle
    from magarro.render.sample_sums import estimated_relmse, resolve

    spp = args.reference_spp or 4 * args.spp
    path = args.reference_dir / f"ref8-{name}-{args.width}x{args.height}-{spp}-d{args.max_depth}.npy"
    if path.is_file():
        data = np.load(path)
    else:
        data = scene.render_sums([Rectangle(0, 0, args.width, args.height)], spp=spp, seed=12345,
                                 max_depth=args.max_depth, rr_depth=scene.baseline.rr_depth).data
        args.reference_dir.mkdir(parents=True, exist_ok=True)
        np.save(path, data)
    return resolve(data), estimated_relmse(data), data


def _scene(name, args) -> None:
    from magarro.agents.master_composition import PassFigures, pass_scales
    from magarro.agents.sample_plan import pixel_variance, task_shape
    from magarro.render.block_cost import block_costs, cost_map
    from magarro.render.importance import analysis_map
    from magarro.render.metrics import relmse
    from magarro.render.partition import partition
    from magarro.ontology.rectangle import Rectangle
    from magarro.render import sample_map
    from magarro.render.sample_map import block_size, expand, pooled
    from magarro.render.sample_sums import SumsAccumulator, estimated_relmse
    from magarro.render.scene import load_scene
    from magarro.rules.pixel_allocation import PACKET_SAMPLES, block_counts, block_shape
    from magarro.rules.sample_allocation import TaskFigures, allocate
    from magarro.scenes import Baseline

    w, h, spp, depth = args.width, args.height, args.spp, args.max_depth
    scene = load_scene(name, width=w, height=h, baseline=Baseline(spp=spp, max_depth=depth))
    rr = scene.baseline.rr_depth
    whole = Rectangle(0, 0, w, h)
    t0 = time.perf_counter()
    reference, ref_error, ref_data = _reference(scene, name, args)
    ref_spp = args.reference_spp or 4 * spp
    print(f"{name}: reference {ref_spp} spp, own relMSE {ref_error:.6f} "
          f"({time.perf_counter() - t0:.0f} s)", flush=True)
    imap = analysis_map(scene)
    tasks = [t.rect for t in partition(imap, level=3, tasks=16).tasks]
    cost_px = np.maximum(imap.cost, 1e-12)           # relative: only ratios matter here
    scene.render_sums([Rectangle(0, 0, 1, 1)], spp=1, seed=0, max_depth=depth, rr_depth=rr)

    def render(rects, n, seed, counts=None, mean=None):
        c0 = _cpu()
        sums = scene.render_sums(rects, spp=mean or n, seed=seed, max_depth=depth, rr_depth=rr,
                                 weight=1.0 / (mean or n) if counts is not None else 1.0,
                                 counts=counts)
        return sums, _cpu() - c0

    def error(data):
        return relmse(reference, SumsAccumulator_image(data)) - ref_error

    rows = []
    uniform, cpu_u = render([whole], spp, 1)
    rows.append(("uniform", error(uniform.data), spp * w * h, cpu_u, 1.0))
    print(f"  uniform: relMSE {rows[-1][1]:.6f}, brightness / reference's "
          f"{uniform.image().mean() / reference.mean():.4f}", flush=True)

    def planned(first_spp, first_seed, per_block, map_cost, oracle=False, packet=None,
                weight=None):
        """The first pass (pilot or round), the allocation after it, and the passes."""
        first, cpu_first = render([whole], first_spp, first_seed)
        var = (pixel_variance(ref_data, ref_spp) if oracle
               else pixel_variance(first.data, first_spp))
        figures, shapes, costs = [], {}, {}
        for i, r in enumerate(tasks):
            c_map, pixels = pooled(cost_px, r, block_size(r))
            c = float((c_map * pixels).sum() / pixels.sum())
            if map_cost:     # the Analyst's cost map of the task, as the Master uses it
                c = block_costs(cost_map(cost_px, r), c, r)
            if per_block:
                shape = task_shape(var, r, c, cost_weight=weight)
            else:
                v, _ = pooled(var, r, block_size(r))
                shape = block_shape(np.full_like(v, (v * pixels).sum() / pixels.sum()),
                                    np.broadcast_to(c, v.shape), pixels)
                shape = dataclasses.replace(shape, block=block_size(r))
            shapes[i], costs[i] = shape, c
            figures.append(TaskFigures(task_id=str(i), pixels=r.size, variance=shape.variance,
                                       cost=shape.cost, done_spp=first_spp))
        budget = sum(f.pixels * (cost_px[r.slices].mean()) * (spp - first_spp)
                     for f, r in zip(figures, tasks))
        plan = allocate(figures, baseline_spp=spp, budget_seconds=budget)
        total = SumsAccumulator(w, h)
        total.data += first.data
        passes, samples, cpu = [], first_spp * w * h, cpu_first
        cost = first_spp * float(cost_px.sum())     # what the plan believes it spends
        for i, r in enumerate(tasks):
            shape = shapes[i]
            n = max(2, plan.spp[str(i)] - first_spp)
            counts = expand(block_counts(shape.shape, n, packet=packet or PACKET_SAMPLES),
                            r, shape.block)
            cost += float((counts * expand(np.broadcast_to(costs[i], shape.shape.shape), r,
                                           shape.block)).sum())
            sums, seconds = render([r], n, 100 + i, counts=counts, mean=n)
            cpu += seconds
            samples += int(counts.sum())
            passes.append((sums, PassFigures(task_id=str(i), pixels=r.size, density=1.0,
                                             samples=float(counts.sum()))))
        scales = pass_scales([p for _, p in passes], pilot_spp=first_spp,
                             pilot_tasks={str(i) for i in range(len(tasks))})
        for (sums, _), k in zip(passes, scales):
            total.add(sums.region, sums.data * k)
        return (total.data, samples, cpu, plan.estimated_error / plan.uniform_error,
                cost / (spp * float(cost_px.sum())))

    pilot = max(2, round(args.pilot * spp))
    first = max(2, round(args.first * spp))
    variants = {
        "task": ("task (pilot 2%)", pilot, False, False, False),
        "task-1": ("task (pilot 2%), any count", pilot, False, False, False),
        "block": ("block, pilot 2%, cost map (default)", pilot, True, True, False),
        "block-1": ("block, pilot 2%, cost map, any count", pilot, True, True, False),
        "block-flat": ("block, pilot 2%, cost uniform in a task", pilot, True, False, False),
        "block-flat-1": ("block, pilot 2%, cost uniform in a task, any count (before)", pilot,
                         True, False, False),
        "round": (f"block, round {args.first:.0%}", first, True, True, False),
        "oracle": ("block, reference's variance (bound)", pilot, True, True, True),
        "block4": ("block of 4 px, pilot 2%", pilot, True, True, False),
        "oracle4": ("block of 4 px, reference's variance (bound)", pilot, True, True, True),
    }
    for key in args.variants:
        if key.startswith("block-w"):    # block-wA: the cost map, shape sqrt(v / c^A)
            variants[key] = (f"block, pilot 2%, cost map, shape by c^{key[7:]}", pilot, True,
                             True, False)
        label, n0, per_block, map_cost, oracle = variants[key]
        sample_map.MIN_BLOCK, sample_map.MAX_BLOCKS = (4, 4096) if key.endswith("4") else (8, 1024)
        weight = float(key.split("-w")[1]) if "-w" in key else None
        data, samples, cpu, predicted, cost = planned(
            n0, 2, per_block, map_cost, oracle, packet=1 if key.endswith("-1") else None,
            weight=weight)
        rows.append((label, error(data), samples, cpu, cost))
        print(f"  {label}: relMSE {rows[-1][1]:.6f}, estimated {estimated_relmse(data):.6f}, "
              f"the plan predicted {predicted:.3f} of uniform's; samples "
              f"{samples / rows[0][2]:.3f}, planned cost {cost:.3f}, CPU {cpu:.1f} s "
              f"(uniform's {cpu_u:.1f})", flush=True)
    # uniform again, last: the machine's drift over the run (its CPU is the two's mean)
    _, cpu_again = render([whole], spp, 1)
    rows[0] = rows[0][:3] + ((cpu_u + cpu_again) / 2, 1.0)
    base = rows[0]
    print(f"\n{name} {w}x{h}, {spp} spp (reference's own error {ref_error:.6f} taken off); "
          f"uniform's CPU first {cpu_u:.1f} s, last {cpu_again:.1f} s")
    print("| allocation | relMSE | / uniform | samples / uniform | planned cost / uniform "
          "| CPU s | CPU / uniform | relMSE x CPU / uniform |")
    print("|---|---|---|---|---|---|---|---|")
    for label, err, samples, cpu, cost in rows:
        print(f"| {label} | {err:.6f} | {err / base[1]:.3f} | {samples / base[2]:.3f} | "
              f"{cost:.3f} | {cpu:.1f} | {cpu / base[3]:.3f} | "
              f"{err * cpu / (base[1] * base[3]):.3f} |", flush=True)
    print()


def SumsAccumulator_image(data):
    from magarro.render.sample_sums import resolve

    return resolve(data)


if __name__ == "__main__":
    main()
