"""The paper's Tables 1 and 2 with an error column, error against time, equal-time comparison,
scheduling baselines, overhead breakdown and simulated scaling, measured side by side in one run.

    .venv/bin/python bench/paper_tables.py                 # the full sweep (about 25 min here)
    .venv/bin/python bench/paper_tables.py --quick         # a smoke run (tiny image, 1 repeat)

Writes bench/results/paper_tables-issue10.json (every number, every run) and
docs/bench-paper-*.png, prints the tables. Every configuration runs under the paper's fuzzy
rules (`--rules paper`: the agents lower samples and depth and choose bands) and, beside it,
under the default rules (`samples`: the Master allocates samples per task and block from the
pilot within `--opt`'s share of the baseline's cost, at the scene's depth and roulette:
unbiased); `--rules` picks. bench/results/paper_tables.json is the run before issue 10 (the
tile path, the paper's rules only), kept for the "before" figures. Real runs use `RenderFarm` (render agents in their own OS processes over the embedded
XMPP server) with 1 and 2 agents; more agents do not fit this 2-core machine, so columns beyond
2 agents are simulated (`bench/scaling_sim.py`) and labelled so. Times are medians of the
repeats; everything else in a column was measured in the same run. The machine is shared:
absolute times are noisy, ratios measured side by side are the figures to read.
"""

from __future__ import annotations

import argparse
import json
import platform as _stdlib_platform  # noqa: F401  (the stdlib one: no magarro.platform here)
import statistics
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

from farm_runs import Config, run_sweep  # noqa: E402
from plain_curve import curve_of, error_at_time, measure_samples, time_at_error  # noqa: E402
from scaling_sim import Overheads, SimAgent, SimTask, simulate  # noqa: E402
from tile_costs import CostMap, equal_strips, equal_tiles, measure_cost_map, measure_tiles  # noqa: E402

OPTS = ("VS", "S", "N", "B", "VB")


def log(text: str) -> None:
    print(text, flush=True)


def median(values):
    values = [v for v in values if v is not None]
    return statistics.median(values) if values else None


def rendered_area(row: dict, width: int, height: int) -> float:
    """Pixels rendered (tiles grown by their bands, clipped) over the image's pixels; a task's
    top-up passes cover its pixels again and are counted in its samples, not here."""
    total = 0
    for t in row["per_task"]:
        if t.get("pass", 0):
            continue
        x, y, w, h = t["rect"]
        b = t["band"]
        total += (min(width, x + w + b) - max(0, x - b)) * (min(height, y + h + b) - max(0, y - b))
    return total / (width * height)


def spp_mean(row: dict, width: int, height: int) -> float:
    """Samples per pixel of the image in the final image: each pass's spp over its task's rect
    (a per-block map's mean), plus the pilot's where it is added into the image (rules samples;
    the paper's rules throw it away). The same measure as before issue 10: band pixels are not
    counted (`samples_rendered` counts them)."""
    total = sum(t["spp"] * t["rect"][2] * t["rect"][3] for t in row["per_task"])
    pilot = row.get("render_path", {}).get("pilot") or {}
    if pilot.get("added"):
        total += pilot["spp"] * width * height
    return total / (width * height)


def samples_rendered(row: dict, width: int, height: int) -> float | None:
    """Samples rendered per image pixel as the report counts them (bands included, pilot not)."""
    rendered = row.get("render_path", {}).get("rendered_samples")
    return None if rendered is None else rendered / (width * height)


def cells(rows: list[dict], width: int, height: int) -> dict:
    """Median time, phases and error per (agents, config) over the repeats."""
    out: dict = {}
    for row in rows:
        out.setdefault((row["agents"], row["config"]), []).append(row)
    table = {}
    for (agents, key), group in out.items():
        table[f"{agents}:{key}"] = {
            "agents": agents, "config": key, "runs": len(group),
            "seconds": median(r["master_seconds"] for r in group),
            "seconds_all": [round(r["master_seconds"], 3) for r in group],
            "cpu_seconds": median(r.get("cpu_seconds") for r in group),
            "rendering": median(r["phases"].get("rendering") for r in group),
            "phases": {p: median(r["phases"].get(p) for r in group)
                       for p in ("analysis", "profiling", "rendering", "composition")},
            "relmse": median(r["error"]["relmse"] for r in group if r["error"]),
            "flip": median(r["error"]["flip"] for r in group if r["error"]),
            "rendered_area": median(rendered_area(r, width, height) for r in group),
            "spp_mean": median(spp_mean(r, width, height) for r in group),
            "samples_rendered": median(samples_rendered(r, width, height) for r in group),
            "depths": sorted({t["max_depth"] for r in group for t in r["per_task"]}, reverse=True),
            "rules": group[0].get("rules", "paper"),
            "biased": sorted({n for r in group for n in r.get("render_path", {}).get("biased") or ()}),
            "kernels_per_agent": median(max((r.get("render_path", {}).get("kernels") or {0: 0}).values())
                                        for r in group),
            "cold_seconds": median(r.get("cold_seconds") for r in group),
            "sum_t_real": median(sum(t["t_real"] for t in r["per_task"]) for r in group),
        }
    return table


# -- the scheduling model, fed by measured costs and measured latencies --------------------------

def overheads_of(rows: list[dict]) -> Overheads:
    gaps = [r["trace"]["auction_gap_s"]["median"] for r in rows if r["trace"]["auction_gap_s"]["median"]]
    extra = [r["trace"]["agent_extra_s"]["median"] for r in rows if r["trace"]["agent_extra_s"]["median"]]
    return Overheads(dispatch_s=max(0.0, median(gaps) or 0.0), report_s=max(0.0, median(extra) or 0.0))


def predict_rendering(row: dict, overheads: Overheads) -> float:
    """The rendering phase of one real run predicted from its own measured T_real per task."""
    tasks = [SimTask(id=t["task"], cost=t["t_real"], estimate=t["t_est"] or t["C"]) for t in row["per_task"]]
    agents = [SimAgent(name=f"a{i}") for i in range(row["agents"])]
    return simulate(tasks, agents, overheads=overheads).makespan


def scheduling_table(costmap, task_sets: dict, agent_counts, overheads: Overheads, width: int, height: int):
    rows = []
    for n in agent_counts:
        schemes = {
            "equal tiles 32px, pulled (Mitsuba 0.6)": ([SimTask(id=str(i), cost=costmap.seconds(r), estimate=0)
                                                        for i, r in enumerate(equal_tiles(width, height, 32))], "fifo"),
            "equal tiles 16px, pulled (Flamenco-like)": ([SimTask(id=str(i), cost=costmap.seconds(r), estimate=0)
                                                          for i, r in enumerate(equal_tiles(width, height, 16))], "fifo"),
            f"{n} equal strips": ([SimTask(id=str(i), cost=costmap.seconds(r), estimate=0)
                                   for i, r in enumerate(equal_strips(width, height, n))], "fifo"),
        }
        for key, tasks in task_sets.items():
            schemes[f"MAgarRO {key}"] = (tasks, "largest-first")
        for name, (tasks, policy) in schemes.items():
            crew = [SimAgent(name=f"a{i}") for i in range(n)]
            s = simulate(tasks, crew, policy=policy, overheads=overheads)
            bare = simulate(tasks, crew, policy=policy)
            rows.append({"agents": n, "scheme": name, "tasks": len(tasks), "makespan": s.makespan,
                         "ideal": s.ideal, "ratio": s.ratio, "ratio_no_messages": bare.ratio})
    return rows


def scaling_rows(task_sets_by_count: dict, overheads: Overheads, counts=(1, 2, 4, 8, 16, 32, 64)):
    rows = []
    for n in counts:
        t = min((k for k in task_sets_by_count if k >= 4 * n), default=max(task_sets_by_count))
        tasks = task_sets_by_count[t]
        homo = simulate(tasks, [SimAgent(name=f"a{i}") for i in range(n)], overheads=overheads)
        speeds = [4 ** (i / (n - 1)) if n > 1 else 1.0 for i in range(n)]
        hetero = simulate(tasks, [SimAgent(name=f"a{i}", speed=s) for i, s in enumerate(speeds)],
                          overheads=overheads)
        row = {"agents": n, "tasks": len(tasks), "homogeneous": homo.makespan, "ideal": homo.ideal,
               "ratio": homo.ratio, "hetero_4x": hetero.makespan, "hetero_ideal": hetero.ideal,
               "hetero_ratio": hetero.ratio}
        if n >= 2:
            failing = max(1, n // 4)
            for label, detect in (("fail_liveness_2s", 2.0), ("fail_deadline_30s", 30.0)):
                agents = [SimAgent(name=f"a{i}", fails_at=0.5 * homo.makespan if i < failing else None)
                          for i in range(n)]
                f = simulate(tasks, agents, overheads=Overheads(dispatch_s=overheads.dispatch_s,
                                                                 report_s=overheads.report_s, detect_s=detect))
                row[label] = f.makespan
                row[label + "_retried"] = f.retried
            row["failing_agents"] = failing
        rows.append(row)
    return rows


# -- main -----------------------------------------------------------------------------------------

def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="tiny image, one repeat: a smoke run")
    parser.add_argument("--scene", default="hetero")
    parser.add_argument("--width", type=int, default=160)
    parser.add_argument("--height", type=int, default=120)
    parser.add_argument("--spp", type=int, default=256, help="the unoptimised baseline's samples")
    parser.add_argument("--max-depth", type=int, default=8)
    parser.add_argument("--tasks", type=int, default=16)
    parser.add_argument("--reference-spp", type=int, default=4096)
    parser.add_argument("--repeats", type=int, default=3, help="real runs per cell (median)")
    parser.add_argument("--plain-repeats", type=int, default=2,
                        help="plain renders per sample count, before and after the real runs each")
    parser.add_argument("--long-spp", type=int, default=6144,
                        help="samples of the long run for the overhead breakdown (0: skip it)")
    parser.add_argument("--long-width", type=int, default=320)
    parser.add_argument("--long-height", type=int, default=240)
    parser.add_argument("--sim-spp", type=int, default=1024,
                        help="samples the simulated schedules assume (measured costs scaled: t = a + b spp)")
    parser.add_argument("--rules", default="paper,samples",
                        help="rule sets to run every configuration under, comma-separated (paper, samples)")
    parser.add_argument("--cost-path", default="kernel", choices=("kernel", "crop"),
                        help="what the cost map times: the pixel kernel (agents now) or mi.render crops")
    parser.add_argument("--out", type=Path, default=HERE / "results" / "paper_tables-issue10.json")
    parser.add_argument("--plots", type=Path, default=ROOT / "docs")
    parser.add_argument("--before", type=Path, default=HERE / "results" / "paper_tables.json",
                        help="a run before issue 10 to print beside this one (same scene, size and spp)")
    parser.add_argument("--plot-prefix", default="bench-paper-",
                        help="plot file names' prefix (bench-: the run before issue 10's names)")
    args = parser.parse_args()
    if args.quick:
        args.width, args.height, args.spp, args.reference_spp = 64, 48, 16, 128
        args.repeats, args.plain_repeats, args.long_spp, args.tasks, args.sim_spp = 1, 1, 0, 8, 64
    started = time.perf_counter()
    stamp = time.strftime("%Y-%m-%d %H:%M:%S %Z")

    import drjit as dr

    from magarro.render.importance import importance_map
    from magarro.render.partition import partition
    from magarro.render.reference import reference_image
    from magarro.render.scene import load_scene
    from magarro.scenes import Baseline

    baseline = Baseline(spp=args.spp, max_depth=args.max_depth)
    scene = load_scene(args.scene, width=args.width, height=args.height, baseline=baseline)
    t0 = time.perf_counter()
    reference, ref_path, cached = reference_image(scene, spp=args.reference_spp)
    log(f"{args.scene} {scene.width}x{scene.height}, baseline {args.spp} spp depth {args.max_depth}, "
        f"{scene.variant}; reference {args.reference_spp} spp ({'cached' if cached else 'rendered'} "
        f"{time.perf_counter() - t0:.1f}s) {ref_path}")

    # 1. plain Mitsuba: the reference curve and the unoptimised single-process time
    spps = sorted({max(1, args.spp // 16), args.spp // 8, args.spp // 4, args.spp // 2, args.spp,
                   2 * args.spp, 4 * args.spp} - {0})
    log(f"plain Mitsuba, full image, {dr.thread_count()} threads, spp {spps} (first pass)")
    scene.render(spp=1, max_depth=args.max_depth, seed=1)          # compile the full-image kernel
    samples = measure_samples(scene, reference, spps=spps, max_depth=args.max_depth, repeats=args.plain_repeats)

    # 2. real runs through the agents
    rule_sets = [r.strip() for r in args.rules.split(",") if r.strip()]
    unknown = sorted(set(rule_sets) - {"paper", "samples"})
    if unknown or not rule_sets:
        parser.error(f"--rules: unknown rule sets {unknown} (paper, samples)")
    configs = [Config(level=lv, opt=o, rules=rules) for rules in rule_sets
               for lv, o in [(1, "N"), (2, "N"), (3, "N")] + [(3, o) for o in OPTS if o != "N"]]
    runs_root = Path("/tmp") / "magarro-bench-runs"
    common = dict(scene=args.scene, width=args.width, height=args.height, max_depth=args.max_depth,
                  tasks=args.tasks, runs_root=runs_root, log=log)
    log(f"real runs: agents 1, 2 x {[c.key for c in configs]} x {args.repeats} repeats")
    rows = run_sweep((1, 2), configs, spp=args.spp, repeats=args.repeats, reference=reference, **common)
    log("plain Mitsuba, second pass (after the real runs)")
    samples += measure_samples(scene, reference, spps=spps, max_depth=args.max_depth,
                               repeats=args.plain_repeats, seed0=77)
    curve = curve_of(samples)
    for p in curve:
        log(f"  {p.spp:5d} spp: {p.seconds:.3f}s (all: {', '.join(f'{t:.2f}' for t in p.seconds_all)}; "
            f"CPU {p.cpu_seconds:.2f}s)  "
            f"relMSE {p.relmse:.4g}  FLIP {p.flip:.4g}")
    plain = next(p for p in curve if p.spp == args.spp)
    table = cells(rows, scene.width, scene.height)
    long_rows = []
    if args.long_spp:
        log(f"long run for the overhead breakdown: 2 agents, L3-N, {args.long_width}x{args.long_height}, "
            f"{args.long_spp} spp, no warm-up work")
        same = (args.long_width, args.long_height) == (scene.width, scene.height)
        long_rows = run_sweep((2,), [Config(level=3, opt="N", rules=r) for r in rule_sets],
                              spp=args.long_spp, repeats=1,
                              reference=reference if same else None, warmup=False,
                              **{**common, "width": args.long_width, "height": args.long_height})

    # 3. measured per-tile costs on one thread (one render agent's share) and the cost model
    dr.set_thread_count(1)
    t0 = time.perf_counter()
    costmap = measure_cost_map(scene, spp=args.spp, max_depth=args.max_depth, block=8, path=args.cost_path)
    imap = importance_map(scene)
    parts = {lv: partition(imap, level=lv, tasks=args.tasks) for lv in (1, 2, 3)}
    direct = {lv: measure_tiles(scene, [t.rect for t in p.tasks], spp=args.spp, max_depth=args.max_depth,
                                path=args.cost_path)
              for lv, p in parts.items()}
    pairs = [(costmap.seconds(task.rect), measured) for lv, p in parts.items()
             for task, measured in zip(p.tasks, direct[lv])]
    raw_check = [m / d for m, d in pairs]
    # one calibration factor on the variable part, fit on the directly measured tiles (small
    # blocks cost more per sample than big tiles: less work per vectorised call)
    scale = median([(d - costmap.fixed) / (m - costmap.fixed) for m, d in pairs if m > costmap.fixed])
    costmap = CostMap(density=costmap.density * scale, fixed=costmap.fixed, margin=costmap.margin,
                      block=costmap.block)
    model_check = [costmap.seconds(task.rect) / measured for lv, p in parts.items()
                   for task, measured in zip(p.tasks, direct[lv])]
    log(f"cost map ({costmap.block}px blocks, 1 thread, {args.cost_path} path) in {time.perf_counter() - t0:.1f}s: fixed "
        f"{1000 * costmap.fixed:.1f} ms/call, whole image {costmap.total():.2f}s; model/measured per tile "
        f"before calibration: median {median(raw_check):.2f}; calibrated by x{scale:.3f}: median "
        f"{median(model_check):.2f}, range {min(model_check):.2f}-{max(model_check):.2f} "
        f"({len(model_check)} tiles)")
    task_sets = {f"level {lv}, {len(p.tasks)} tasks": [SimTask(id=t.task_id, cost=c, estimate=t.cost)
                                                      for t, c in zip(p.tasks, direct[lv])]
                 for lv, p in parts.items()}
    by_count = {}
    for count in sorted({args.tasks, 64, 256}):
        p3 = partition(imap, level=3, tasks=count, min_size=4)
        by_count[len(p3.tasks)] = [SimTask(id=t.task_id, cost=costmap.seconds(t.rect), estimate=t.cost)
                                   for t in p3.tasks]
    for count, tasks in by_count.items():
        if count != len(parts[3].tasks):
            task_sets[f"level 3, {count} tasks (cost model)"] = tasks

    overheads = overheads_of(rows + long_rows)
    validation = [{"agents": r["agents"], "config": r["config"], "repeat": r["repeat"], "spp": sp,
                   "real_rendering": r["phases"]["rendering"],
                   "predicted": predict_rendering(r, overheads)}
                  for r, sp in [(r, args.spp) for r in rows] + [(r, args.long_spp) for r in long_rows]]
    # the simulated schedules assume --sim-spp samples: measured costs scaled as t = a + b spp
    k = args.sim_spp / args.spp
    costmap = CostMap(density=costmap.density * k, fixed=costmap.fixed, margin=costmap.margin,
                      block=costmap.block)
    at_sim_spp = lambda tasks: [SimTask(id=t.id, cost=costmap.fixed + (t.cost - costmap.fixed) * k,  # noqa: E731
                                   estimate=t.estimate) for t in tasks]
    task_sets = {key: (tasks if "cost model" in key else at_sim_spp(tasks)) for key, tasks in task_sets.items()}
    by_count = {n: [SimTask(id=t.id, cost=costmap.fixed + (t.cost - costmap.fixed) * k, estimate=t.estimate)
                    for t in tasks] for n, tasks in by_count.items()}
    for key in list(task_sets):
        if "cost model" in key:
            n = int(key.split(", ")[1].split()[0])
            task_sets[key] = by_count[n]
    sched = scheduling_table(costmap, task_sets, (2, 4, 8), overheads, scene.width, scene.height)
    scaling = scaling_rows(by_count, overheads)
    # the same schedule with 16x the work per task (16x the samples, or a 4x4 larger image)
    big = {n: [SimTask(id=t.id, cost=costmap.fixed + (t.cost - costmap.fixed) * 16, estimate=t.estimate)
               for t in tasks] for n, tasks in by_count.items()}
    scaling_big = scaling_rows(big, overheads)
    for v in validation:
        v["error"] = v["predicted"] / v["real_rendering"] - 1

    results = {
        "date": stamp, "machine": "2 cores, shared with other helpers' test runs (load noted below)",
        "load_average": list(__import__("os").getloadavg()),
        "command": " ".join(["python", "bench/paper_tables.py", *sys.argv[1:]]),
        "scene": {"name": args.scene, "width": scene.width, "height": scene.height, "spp": args.spp,
                  "max_depth": args.max_depth, "tasks": args.tasks, "variant": scene.variant,
                  "reference_spp": args.reference_spp},
        "rule_sets": rule_sets, "cost_path": args.cost_path,
        "plain_curve": [p.as_dict() for p in curve], "plain_samples": samples, "sim_spp": args.sim_spp, "plain_baseline_seconds": plain.seconds,
        "cells": table, "runs": rows, "long_runs": long_rows,
        "overheads_model": {"dispatch_s": overheads.dispatch_s, "report_s": overheads.report_s},
        "cost_model_ratio": {"median": median(model_check), "min": min(model_check), "max": max(model_check),
                             "uncalibrated_median": median(raw_check), "calibration": scale},
        "scheduling": sched, "scaling": scaling, "scaling_16x": scaling_big, "validation": validation,
        "cost_fixed_s": costmap.fixed,
        "task_sets_at_sim_spp": {key: [[t.id, t.cost, t.estimate] for t in tasks] for key, tasks in task_sets.items()},
        "seconds": time.perf_counter() - started,
    }
    from report_tables import (before_cells, equal_time_rows, long_run_comparison, overhead_breakdown,
                               plot_all, print_all)

    if args.before and args.before.is_file() and args.before.resolve() != args.out.resolve():
        old = json.loads(args.before.read_text())
        same = {k: old["scene"].get(k) for k in ("name", "width", "height", "spp", "max_depth")} == \
            {"name": args.scene, "width": scene.width, "height": scene.height, "spp": args.spp,
             "max_depth": args.max_depth}
        if same:
            results["before"] = {"file": str(args.before.relative_to(ROOT)) if args.before.is_relative_to(ROOT)
                                 else str(args.before), **before_cells(old)}

    results["equal_time"] = equal_time_rows(table, curve, error_at_time, time_at_error, tuple(rule_sets))
    results["long_comparison"] = long_run_comparison(results)
    results["overhead"] = [overhead_breakdown(r) for r in (long_rows or rows[-1:])]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=1, default=float))
    print_all(results, log)
    plot_all(results, args.plots, suffix="-quick" if args.quick else "", prefix=args.plot_prefix)
    log(f"wrote {args.out} and plots in {args.plots} ({time.perf_counter() - started:.0f}s in all)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
