"""Does the plan's cost model hold, and what could an allocation gain at best? (issue 10)

    .venv/bin/python bench/sample_costs.py [--scenes cornell hetero] [--parts count map task gain]
        [--reference-dir /tmp/lead-ref]     # ref8-SCENE-640x480-4096-d8.npy sums (gain only)

At 640x480, max_depth 8, one drjit thread (an agent's), process CPU seconds:

- count: the CPU a sample of pixels that all have k samples, k = 16 .. 1024, uniform launches
  and sample-map launches of equal counts, over one 40-pixel column of the image; relative to
  uniform at 256 (medians of 3, interleaved). Does a pixel's count change a sample's cost?
- map: per task of the Analyst's 16-task partition, the Master's block map (a 5-spp pilot's
  variance, the Analyst's cost map, `--mean` samples a pixel) rendered beside a uniform render of
  the same samples: a map sample's cost over a uniform one, as the cost model predicts it and as
  measured (best of 2). Does the cost map hold inside a task?
- task: each task's true cost a sample (uniform 32 spp, medians of 3) against the map's mean of
  cost^a for a = 1 .. 0: which power of the map tells the tasks' costs apart?
- gain: the least error x cost an allocation by blocks of b pixels could reach, over uniform's,
  with the variance of one sample per pixel taken from 4 renders of 64 spp against the
  reference (allocated by its 3x3 mean for b = 1) and the cost of a sample the Analyst's map^0.5 (or flat):
  a bound on what any sample allocation can win on the scene.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

COUNTS = (16, 32, 64, 128, 256, 512, 1024)


def allocation_gain(variance: np.ndarray, cost: np.ndarray, block: int, *,
                    spread: float = 8.0, plan_variance: np.ndarray | None = None) -> float:
    """Error x cost of n ~ sqrt(v_b / c) (v pooled per `block` x `block` pixels, n kept within
    `spread` of its mean) over uniform's, both judged on the per-pixel `variance` and `cost`;
    `plan_variance` (default `variance`) is the v the allocation is made from."""
    v, c = (np.asarray(a, dtype=np.float64) for a in (variance, cost))
    plan = v if plan_variance is None else np.asarray(plan_variance, dtype=np.float64)
    if plan.shape != v.shape:
        raise ValueError(f"plan variance {plan.shape} and variance {v.shape} differ in shape")
    if v.shape != c.shape or v.ndim != 2:
        raise ValueError(f"variance {v.shape} and cost {c.shape} must be one 2-D shape")
    if block < 1 or not (np.isfinite(v).all() and np.isfinite(c).all()) or (c <= 0).any():
        raise ValueError("block >= 1, finite variance and positive cost needed")
    h, w = v.shape
    hb, wb = -(-h // block), -(-w // block)
    padded = np.pad(plan, ((0, hb * block - h), (0, wb * block - w)), mode="edge")
    pooled = padded.reshape(hb, block, wb, block).mean(axis=(1, 3))
    vb = np.repeat(np.repeat(pooled, block, axis=0), block, axis=1)[:h, :w]
    n = np.sqrt(np.maximum(vb, 1e-30) / c)
    n = np.clip(n / n.mean(), 1.0 / spread, spread)
    return float((v / n).mean() * (c * n).mean() / (v.mean() * c.mean()))


def _cpu(fn) -> float:
    started = time.process_time()
    fn()
    return time.process_time() - started


def count_part(scene) -> None:
    from magarro.ontology.rectangle import Rectangle
    from magarro.render import pixel_kernel

    rect = [Rectangle(scene.width * 3 // 8, 0, scene.width // 16, scene.height)]
    depth, rr = scene.baseline.max_depth, scene.baseline.rr_depth

    def run(k, kind, seed):
        counts = np.full(rect[0].size, k, dtype=np.int64) if kind == "map" else None
        return _cpu(lambda: pixel_kernel.render_sums(scene, rect, spp=k, seed=seed,
                                                     max_depth=depth, rr_depth=rr, counts=counts))

    for kind in ("uniform", "map"):
        run(16, kind, 0)
    cpu = {(k, kind): [] for k in COUNTS for kind in ("uniform", "map")}
    for repeat in range(3):
        for k in COUNTS:
            for kind in ("uniform", "map"):
                cpu[(k, kind)].append(run(k, kind, repeat + 1))
    base = statistics.median(cpu[(256, "uniform")]) / 256
    print(f"{scene.name}: CPU a sample over uniform's at 256 (load {os.getloadavg()[0]:.1f})")
    for k in COUNTS:
        print(f"  k {k:5d}  " + "  ".join(
            f"{kind} {statistics.median(cpu[(k, kind)]) / k / base:.3f}"
            for kind in ("uniform", "map")), flush=True)


def _plan_inputs(scene):
    from magarro.ontology.rectangle import Rectangle
    from magarro.render.importance import analysis_map
    from magarro.render.partition import partition

    imap = analysis_map(scene)
    tasks = [t.rect for t in partition(imap, level=3, tasks=16).tasks]
    whole = Rectangle(0, 0, scene.width, scene.height)
    return np.maximum(imap.cost, 1e-12), tasks, whole


def map_part(scene, mean: int) -> None:
    from magarro.agents.sample_plan import pixel_variance, task_shape
    from magarro.render.block_cost import block_costs, cost_map
    from magarro.render.sample_map import block_size, expand, pooled
    from magarro.rules.pixel_allocation import PACKET_SAMPLES, block_counts

    depth, rr = scene.baseline.max_depth, scene.baseline.rr_depth
    cost_px, tasks, whole = _plan_inputs(scene)
    pilot = scene.render_sums([whole], spp=5, seed=2, max_depth=depth, rr_depth=rr)
    variance = pixel_variance(pilot.data, 5)
    rows = []
    for i, r in enumerate(tasks):
        c_map, pixels = pooled(cost_px, r, block_size(r))
        c = block_costs(cost_map(cost_px, r), float((c_map * pixels).sum() / pixels.sum()), r)
        shape = task_shape(variance, r, c)
        counts = expand(block_counts(shape.shape, mean, packet=PACKET_SAMPLES), r, shape.block)
        c_px = expand(np.broadcast_to(c, shape.shape.shape), r, shape.block)
        predicted = float((counts * c_px).sum()) / (counts.mean() * float(c_px.sum()))
        n = int(round(counts.mean()))
        map_cpu, uniform_cpu = [], []
        for repeat in range(2):
            map_cpu.append(_cpu(lambda: scene.render_sums(
                [r], spp=mean, seed=10 + repeat, max_depth=depth, rr_depth=rr, counts=counts,
                weight=1.0 / mean)))
            uniform_cpu.append(_cpu(lambda: scene.render_sums(
                [r], spp=n, seed=20 + repeat, max_depth=depth, rr_depth=rr)))
        measured = (min(map_cpu) / counts.sum()) / (min(uniform_cpu) / (n * r.size))
        rows.append((predicted, measured, min(map_cpu)))
        print(f"  {scene.name} task {i:2d} {r.width}x{r.height} counts {counts.min()}-"
              f"{counts.max()}: a map sample over a uniform one, predicted {predicted:.3f}, "
              f"measured {measured:.3f}", flush=True)
    figures = np.array(rows)
    weight = figures[:, 2] / figures[:, 2].sum()
    print(f"{scene.name}: CPU-weighted, predicted {np.sum(weight * figures[:, 0]):.3f}, "
          f"measured {np.sum(weight * figures[:, 1]):.3f}", flush=True)


def task_part(scene) -> None:
    from scipy.stats import spearmanr

    depth, rr = scene.baseline.max_depth, scene.baseline.rr_depth
    cost_px, tasks, _ = _plan_inputs(scene)
    scene.render_sums(tasks[:1], spp=4, seed=0, max_depth=depth, rr_depth=rr)
    cpu = {i: [] for i in range(len(tasks))}
    for repeat in range(3):
        for i, r in enumerate(tasks):
            cpu[i].append(_cpu(lambda: scene.render_sums([r], spp=32, seed=repeat * 100 + i,
                                                         max_depth=depth, rr_depth=rr)))
    true = np.array([statistics.median(cpu[i]) / r.size for i, r in enumerate(tasks)])
    for power in (1.0, 0.75, 0.5, 0.25):
        predicted = np.array([(cost_px[r.slices] ** power).mean() for r in tasks])
        ratio = true / (predicted / predicted.mean() * true.mean())
        print(f"  {scene.name} map^{power:.2f}: a task's true over predicted cost "
              f"{ratio.min():.2f}-{ratio.max():.2f}, Spearman "
              f"{spearmanr(true, predicted)[0]:.2f}", flush=True)


def gain_part(scene, reference_dir: Path) -> None:
    from scipy.ndimage import uniform_filter

    from magarro.render.importance import analysis_map
    from magarro.render.metrics import RELMSE_EPSILON
    from magarro.render.sample_sums import resolve

    path = reference_dir / f"ref8-{scene.name}-{scene.width}x{scene.height}-4096-d8.npy"
    if not path.is_file():
        print(f"{scene.name}: no reference {path}: gain skipped")
        return
    reference = resolve(np.load(path))
    errors = []
    for s in range(4):
        image = np.asarray(scene.render(spp=64, max_depth=8, seed=100 + s))[..., :3]
        errors.append(((image - reference) ** 2 / (reference ** 2 + RELMSE_EPSILON)).mean(axis=2))
    variance = 64 * np.mean(errors, axis=0)
    cost = analysis_map(scene).cost
    for label, c in (("flat cost", np.ones_like(variance)),
                     ("map^0.5 cost", np.sqrt(cost / cost.mean()))):
        figures = []
        for block in (1, 2, 4, 8, 16, 32, 64):
            plan = uniform_filter(variance, 3) if block == 1 else variance
            figures.append(f"{block}: {allocation_gain(variance, c, block, plan_variance=plan):.3f}")
        print(f"  {scene.name} {label}, error x cost over uniform's by block: "
              + ", ".join(figures), flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", nargs="+", default=["cornell", "hetero"])
    parser.add_argument("--parts", nargs="+", default=["count", "map", "task", "gain"])
    parser.add_argument("--mean", type=int, default=128)
    parser.add_argument("--reference-dir", type=Path, default=Path("/tmp/lead-ref"))
    args = parser.parse_args()

    import drjit as dr

    from magarro.ontology.baseline import Baseline
    from magarro.render.scene import load_scene

    dr.set_thread_count(1)
    print(f"{' '.join(sys.argv[1:])}; load average {os.getloadavg()[0]:.1f}", flush=True)
    for name in args.scenes:
        scene = load_scene(name, width=640, height=480, baseline=Baseline(spp=256, max_depth=8))
        for part in args.parts:
            if part == "count":
                count_part(scene)
            elif part == "map":
                map_part(scene, args.mean)
            elif part == "task":
                task_part(scene)
            elif part == "gain":
                gain_part(scene, args.reference_dir)
            else:
                raise SystemExit(f"unknown part {part!r}: count, map, task or gain")


if __name__ == "__main__":
    main()
