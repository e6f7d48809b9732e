"""Tables and plots of bench/paper_tables.py's results (pure, but for the matplotlib plots).

Simulated columns (more agents than this machine has cores) take the 2-agent runs' measured
T_real per task, schedule them with `scaling_sim.simulate` on N agents, and add the other phases
as measured at 2 agents; their error is the 2-agent error (same per-task settings). They are
always printed under a `sim` heading.
"""

from __future__ import annotations

import dataclasses
import statistics
from pathlib import Path

from scaling_sim import Overheads, SimAgent, SimTask, simulate

OPTS = ("VS", "S", "N", "B", "VB")
SIM_AGENTS = (4, 8)
RULE_LABEL = {"paper": "paper rules (--rules paper)", "samples": "default rules (samples)"}


def config_key(level: int, opt: str, rules: str) -> str:
    """farm_runs.Config.key without the class (the paper's rules carry no suffix)."""
    return f"L{level}-{opt}" + ("" if rules == "paper" else f"-{rules}")


def rule_sets(results: dict) -> list[str]:
    return list(results.get("rule_sets") or ["paper"])


def _fmt(value, spec=".3g"):
    return "-" if value is None else format(value, spec)


def simulated_seconds(results: dict, config: str, agents: int) -> float | None:
    rows = [r for r in results["runs"] if r["agents"] == 2 and r["config"] == config]
    if not rows:
        return None
    o = results["overheads_model"]
    overheads = Overheads(dispatch_s=o["dispatch_s"], report_s=o["report_s"])
    out = []
    for r in rows:
        tasks = [SimTask(id=t["task"], cost=t["t_real"], estimate=t["t_est"] or t["C"]) for t in r["per_task"]]
        rendering = simulate(tasks, [SimAgent(name=f"a{i}") for i in range(agents)], overheads=overheads).makespan
        other = r["master_seconds"] - r["phases"].get("rendering", 0.0)
        out.append(other + rendering)
    return statistics.median(out)


def paper_table(results: dict, configs: list[str], label: str) -> list[str]:
    cells = results["cells"]
    head = f"{label:<15}" + "".join(f"| {n} agent{'s' if n > 1 else ''} (real)          " for n in (1, 2)) + \
        "".join(f"| {n} agents (sim) " for n in SIM_AGENTS) + "| mean spp / depths (2 agents)"
    lines = [head, f"{'':<15}" + "| time s  relMSE   FLIP   " * 2 + "| time s         " * len(SIM_AGENTS)]
    for key in configs:
        line = f"{key:<15}"
        for n in (1, 2):
            c = cells.get(f"{n}:{key}")
            line += "| -                       " if c is None else \
                f"| {_fmt(c['seconds'], '6.2f')}  {_fmt(c['relmse'], '.4f')}  {_fmt(c['flip'], '.4f')} "
        for n in SIM_AGENTS:
            line += f"| {_fmt(simulated_seconds(results, key, n), '6.2f')}         "
        c = cells.get(f"2:{key}") or cells.get(f"1:{key}")
        if c is not None and c.get("spp_mean") is not None:
            line += f"| {c['spp_mean']:.0f} / {', '.join(str(d) for d in c.get('depths') or [])}"
        lines.append(line)
    p = next(c for c in results["plain_curve"] if c["spp"] == results["scene"]["spp"])
    lines.append(f"plain Mitsuba, unoptimised ({p['spp']} spp, full image, one process, all threads): "
                 f"{p['seconds']:.2f}s  relMSE {p['relmse']:.4f}  FLIP {p['flip']:.4f}")
    return lines


def equal_time_rows(table: dict, curve, error_at_time, time_at_error,
                    rules: tuple[str, ...] = ("paper", "samples")) -> list[dict]:
    rows = []
    for rule_set in rules:
        rows += _equal_time_rows(table, curve, error_at_time, time_at_error, rule_set)
    return rows


def _equal_time_rows(table: dict, curve, error_at_time, time_at_error, rules: str) -> list[dict]:
    rows = []
    for agents in (1, 2):
        for opt in OPTS:
            c = table.get(f"{agents}:{config_key(3, opt, rules)}")
            if c is None or c["relmse"] is None:
                continue
            row = {"agents": agents, "opt": opt, "rules": rules, "seconds": c["seconds"],
                   "rendering": c["rendering"], "relmse": c["relmse"], "flip": c["flip"]}
            for basis in ("seconds", "rendering"):
                t = c[basis]
                row[f"plain_relmse_at_{basis}"] = error_at_time(curve, t, metric="relmse") if t else None
                row[f"plain_flip_at_{basis}"] = error_at_time(curve, t, metric="flip") if t else None
            row["plain_seconds_to_relmse"] = time_at_error(curve, c["relmse"], metric="relmse")
            # the same on CPU seconds (less moved by the load than wall time): the farm's
            # processes against plain Mitsuba's process, both measured in this run
            cpu_curve = [dataclasses.replace(p, seconds=p.cpu_seconds) for p in curve
                         if getattr(p, "cpu_seconds", None)]
            row["cpu_seconds"] = c.get("cpu_seconds")
            row["plain_relmse_at_cpu"] = error_at_time(cpu_curve, c["cpu_seconds"], metric="relmse") \
                if c.get("cpu_seconds") and len(cpu_curve) == len(curve) else None
            row["plain_seconds_to_flip"] = time_at_error(curve, c["flip"], metric="flip")
            rows.append(row)
    return rows


def power_fit(curve: list[dict], metric: str = "relmse") -> tuple[float, float]:
    """(c, k) of error = c * seconds^k, least squares in log-log over the plain curve."""
    import math

    xs = [math.log(p["seconds"]) for p in curve]
    ys = [math.log(p[metric]) for p in curve]
    mx, my = statistics.fmean(xs), statistics.fmean(ys)
    k = sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sum((x - mx) ** 2 for x in xs)
    return math.exp(my - k * mx), k


def long_run_comparison(results: dict) -> list[dict]:
    """The long runs against plain Mitsuba's curve extrapolated by its power law (labelled so)."""
    out = []
    for row in results.get("long_runs", []):
        if not row.get("error"):
            continue
        entry = {"agents": row["agents"], "config": row["config"], "seconds": row["master_seconds"],
                 "rendering": row["phases"].get("rendering"), "relmse": row["error"]["relmse"],
                 "flip": row["error"]["flip"]}
        for metric in ("relmse", "flip"):
            c, k = power_fit(results["plain_curve"], metric)
            entry[f"plain_{metric}_at_seconds_extrapolated"] = c * entry["seconds"] ** k
            entry[f"plain_seconds_to_{metric}_extrapolated"] = (entry[metric] / c) ** (1 / k)
            entry[f"fit_{metric}"] = {"c": c, "k": k}
        out.append(entry)
    return out


def overhead_breakdown(row: dict) -> dict:
    """Shares of the Master's wall time (work request to result) of one real run."""
    wall = row["master_seconds"]
    n = row["agents"]
    phases = row["phases"]
    work = sum(t["t_real"] for t in row["per_task"]) / n
    trace = row["trace"]
    auction = trace["auction_gap_total_s"] / n
    agent_extra = trace["agent_extra_total_s"] / n
    rendering = phases.get("rendering", 0.0)
    parts = {"analysis": phases.get("analysis", 0.0), "profiling": phases.get("profiling", 0.0),
             "auction and messages (per agent)": auction,
             "tile transfer, rules, Blackboard in agent (per agent)": agent_extra,
             "idle at the end (imbalance)": max(0.0, rendering - work - auction - agent_extra),
             "composition": phases.get("composition", 0.0)}
    return {"agents": n, "config": row["config"], "wall": wall, "rendering_work_per_agent": work,
            "shares": {k: v / wall for k, v in parts.items()}, "seconds": parts,
            "overhead_share": 1 - work / wall, "messages": trace["messages"],
            "messages_per_task": trace["messages_per_task"], "by_protocol": trace["by_protocol"],
            "farm_startup_s": row["farm_startup_s"]}


def before_cells(before: dict) -> dict:
    """What a run before issue 10 (its results file, read) keeps for the side-by-side table."""
    keep = ("seconds", "relmse", "flip", "spp_mean")
    plain = next((p for p in before["plain_curve"] if p["spp"] == before["scene"]["spp"]), None)
    return {"date": before.get("date"), "scene": before.get("scene"),
            "cells": {k: {f: c.get(f) for f in keep} for k, c in before["cells"].items()},
            "plain_baseline": None if plain is None else
            {f: plain[f] for f in ("spp", "seconds", "relmse", "flip")}}


def before_after_lines(results: dict) -> list[str]:
    """2 agents, each configuration: the tile path before issue 10 (paper rules, its own run),
    the paper rules and the default rules now (this run). Times are from different runs on a
    shared machine: compare each one with its own run's plain Mitsuba (last line)."""
    before = results.get("before")
    if not before:
        return []
    lines = [f"Before and now, 2 agents (time s / relMSE / FLIP / mean spp); before: tile path, "
             f"{before['date']}"]
    lines.append(f"{'config':<8}| {'before (tile path, paper)':<30}| {'now, paper rules':<30}"
                 f"| {'now, default rules (samples)':<30}")

    def cell(c):
        if not c or c.get("seconds") is None:
            return f"{'-':<30}"
        cpu = f" (CPU {c['cpu_seconds']:.1f})" if c.get("cpu_seconds") else ""
        return f"{c['seconds']:.2f}{cpu} / {_fmt(c['relmse'], '.4f')} / {_fmt(c['flip'], '.4f')} / " \
               f"{_fmt(c.get('spp_mean'), '.0f'):<6}"

    cells = results["cells"]
    for level, opt in [(1, "N"), (2, "N"), (3, "N")] + [(3, o) for o in OPTS if o != "N"]:
        key = config_key(level, opt, "paper")
        lines.append(f"{key:<8}| {cell(before['cells'].get('2:' + key))}| {cell(cells.get('2:' + key))}"
                     f"| {cell(cells.get('2:' + config_key(level, opt, 'samples')))}")
    now = next((p for p in results["plain_curve"] if p["spp"] == results["scene"]["spp"]), None)
    b = before.get("plain_baseline")
    if b and now:
        lines.append(f"plain Mitsuba {b['spp']} spp: before {b['seconds']:.2f} / {b['relmse']:.4f} / "
                     f"{b['flip']:.4f}; now {now['seconds']:.2f}"
                     + (f" (CPU {now['cpu_seconds']:.1f})" if now.get("cpu_seconds") else "")
                     + f" / {now['relmse']:.4f} / {now['flip']:.4f}")
    return lines


def print_all(results: dict, log) -> None:
    s = results["scene"]
    log("")
    log(f"== {s['name']} {s['width']}x{s['height']}, baseline {s['spp']} spp depth {s['max_depth']}, "
        f"{s['tasks']} tasks; {results['machine']}; load {results['load_average']}")
    for key, c in sorted(results["cells"].items()):
        if c.get("rendered_area") is not None:
            log(f"  {key}: mean spp {c['spp_mean']:.0f} of {s['spp']}, pixels rendered (bands included) "
                f"{c['rendered_area']:.2f}x the image, cold first run {_fmt(c.get('cold_seconds'), '.2f')}s, "
                f"kernels per agent {_fmt(c.get('kernels_per_agent'))}, biased: "
                f"{'; '.join(c.get('biased') or []) or 'no'}")
    for rules in rule_sets(results):
        log(f"Table 1, {RULE_LABEL.get(rules, rules)}: agents x partitioning level at --opt N "
            "(time: Master's wall, median)")
        for line in paper_table(results, [config_key(lv, "N", rules) for lv in (1, 2, 3)], "level"):
            log(line)
        log(f"Table 2, {RULE_LABEL.get(rules, rules)}: agents x optimisation level at partitioning level 3")
        for line in paper_table(results, [config_key(3, o, rules) for o in OPTS], "opt"):
            log(line)
    for line in before_after_lines(results):
        log(line)
    log("Equal time (plain Mitsuba interpolated on its curve, log-log; '-': outside the measured range)")
    log("agents opt rules    time s  relMSE  | plain relMSE at same time | plain s to same relMSE | FLIP  plain "
        "FLIP same time | rendering phase s, plain relMSE in that time")
    for r in results["equal_time"]:
        log(f"{r['agents']:>6} {r['opt']:<3} {r.get('rules', 'paper'):<8} {r['seconds']:6.2f}  {r['relmse']:.4f}  | "
            f"{_fmt(r['plain_relmse_at_seconds'], '.4f'):>25} | {_fmt(r['plain_seconds_to_relmse'], '.2f'):>22} | "
            f"{r['flip']:.4f} {_fmt(r['plain_flip_at_seconds'], '.4f'):>6}          | "
            f"{_fmt(r['rendering'], '.2f')} {_fmt(r['plain_relmse_at_rendering'], '.4f')} | CPU s "
            f"{_fmt(r.get('cpu_seconds'), '.2f')}, plain relMSE at that CPU time "
            f"{_fmt(r.get('plain_relmse_at_cpu'), '.4f')}")
    log(f"Scheduling (SIMULATED schedule of measured one-thread tile costs at the baseline settings, scaled to "
        f"{results.get('sim_spp')} spp as t = a + b spp; per-task message overheads from the traces)")
    log(f"{'agents':>6} {'scheme':<46} {'tasks':>5} {'makespan s':>10} {'ideal s':>8} {'ratio':>6} "
        f"{'no msgs':>7}")
    for r in results["scheduling"]:
        log(f"{r['agents']:>6} {r['scheme']:<46} {r['tasks']:>5} {r['makespan']:>10.3f} {r['ideal']:>8.3f} "
            f"{r['ratio']:>6.3f} {_fmt(r.get('ratio_no_messages'), '7.3f')}")
    log(f"Scaling (SIMULATED rendering phase, level 3, cost model at {results.get('sim_spp')} spp; per-task overheads "
        f"{1000 * results['overheads_model']['dispatch_s']:.0f} ms before, "
        f"{1000 * results['overheads_model']['report_s']:.0f} ms after each tile, from the traces)")
    for key, title in (("scaling", f"{results.get('sim_spp')} spp"), ("scaling_16x", "16x that work")):
        if key not in results:
            continue
        log(f"-- work per task: {title}")
        log(f"{'agents':>6} {'tasks':>5} {'makespan':>9} {'/ideal':>7} {'4x hetero':>9} {'/ideal':>7} "
            f"{'fail 2s':>8} {'fail 30s':>8}")
        for r in results[key]:
            log(f"{r['agents']:>6} {r['tasks']:>5} {r['homogeneous']:>9.3f} {r['ratio']:>7.3f} "
                f"{r['hetero_4x']:>9.3f} {r['hetero_ratio']:>7.3f} {_fmt(r.get('fail_liveness_2s'), '8.3f'):>8} "
                f"{_fmt(r.get('fail_deadline_30s'), '8.3f'):>8}")
    errs = [v["error"] for v in results["validation"]]
    for n in (1, 2):
        e = [v["error"] for v in results["validation"] if v["agents"] == n]
        if e:
            log(f"validation, {n} agent(s): predicted/real rendering phase - 1: median {statistics.median(e):+.1%}, "
                f"range {min(e):+.1%} .. {max(e):+.1%} over {len(e)} runs")
    if errs:
        log(f"cost model / measured tile time: median {results['cost_model_ratio']['median']:.2f}")
    for e in results.get("long_comparison", []):
        log(f"Long run {e['agents']} agents {e['config']}: {e['seconds']:.1f}s, relMSE {e['relmse']:.5f} "
            f"FLIP {e['flip']:.4f}; plain Mitsuba EXTRAPOLATED (power law relMSE ~ t^"
            f"{e['fit_relmse']['k']:.2f}): relMSE {e['plain_relmse_at_seconds_extrapolated']:.5f} at the same "
            f"time, {e['plain_seconds_to_relmse_extrapolated']:.1f}s to the same relMSE; FLIP "
            f"{e['plain_flip_at_seconds_extrapolated']:.4f} at the same time")
    for o in results["overhead"]:
        log(f"Overhead breakdown, {o['agents']} agents {o['config']}, wall {o['wall']:.1f}s "
            f"(farm start-up {o['farm_startup_s']:.1f}s not included): "
            f"everything but rendering {o['overhead_share']:.1%}; {o['messages']} messages, "
            f"{o['messages_per_task']:.1f} per task")
        for k, v in o["shares"].items():
            log(f"  {k:<55} {o['seconds'][k]:7.2f}s {v:6.1%}")


def plot_all(results: dict, folder: Path, *, suffix: str = "", prefix: str = "bench-") -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    folder.mkdir(parents=True, exist_ok=True)
    written = []
    curve = results["plain_curve"]
    panels = [("relmse", "relMSE", "seconds"), ("flip", "FLIP", "seconds")]
    if all(p.get("cpu_seconds") for p in curve) and any(c.get("cpu_seconds") for c in results["cells"].values()):
        panels.append(("relmse", "relMSE", "cpu_seconds"))   # the fairer axis on a loaded machine
    fig, axes = plt.subplots(1, len(panels), figsize=(6 * len(panels), 5))
    for ax, (metric, name, clock) in zip(axes, panels):
        ax.plot([p[clock] for p in curve], [p[metric] for p in curve], "k-o", label="plain Mitsuba (uniform spp)")
        for p in curve:
            ax.annotate(f"{p['spp']}", (p[clock], p[metric]), fontsize=7, xytext=(3, 3), textcoords="offset points")
        colour = {"paper": "C3", "samples": "C0"}
        for agents, marker in ((1, "s"), (2, "^")):
            for c in results["cells"].values():
                if c["agents"] == agents and c[metric] is not None and c.get(clock):
                    rules = c.get("rules", "paper")
                    ax.plot(c[clock], c[metric], marker, color=colour.get(rules, "C1"), markersize=6)
                    ax.annotate(c["config"].removesuffix("-samples"), (c[clock], c[metric]), fontsize=6,
                                xytext=(3, -8), textcoords="offset points")
        ax.plot([], [], "s", color="grey", label="MAgarRO, 1 agent (real)")
        ax.plot([], [], "^", color="grey", label="MAgarRO, 2 agents (real)")
        for rules in rule_sets(results):
            ax.plot([], [], "o", color=colour.get(rules, "C1"), label=RULE_LABEL.get(rules, rules))
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.yaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_xlabel("wall time (s), shared 2-core machine" if clock == "seconds" else
                      "CPU time (s): plain's process; the farm's processes")
        ax.set_ylabel(name + " vs reference")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    s = results["scene"]
    fig.suptitle(f"Error against run time: {s['name']} {s['width']}x{s['height']}, baseline {s['spp']} spp "
                 f"({results['date']})")
    path = folder / f"{prefix}error-vs-time{suffix}.png"
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    written.append(path)

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(12, 5))
    rows = results["scaling"]
    n = [r["agents"] for r in rows]
    ax.axhline(1.0, color="k", linestyle="--", label="ideal (total work / total speed)")
    ax.axhline(1.05, color="grey", linestyle=":", label="goal: within 5% of ideal")
    ax.plot(n, [r["ratio"] for r in rows], "o-", label="equal agents")
    if "scaling_16x" in results:
        ax.plot(n, [r["ratio"] for r in results["scaling_16x"]], "o--", color="C0", alpha=0.6,
                label="equal agents, 16x the work per task")
    ax.plot(n, [r["hetero_ratio"] for r in rows], "s-", label="speeds 1..4x (ideal over their total speed)")
    ax.plot(n[1:], [r["fail_liveness_2s"] / r["ideal"] for r in rows[1:]], "v-",
            label="1/4 of agents fail at half time, found in 2 s")
    for r in rows:
        ax.annotate(f"{r['tasks']} tasks", (r["agents"], r["ratio"]), fontsize=7, xytext=(3, -10),
                    textcoords="offset points")
    ax.set_xscale("log", base=2)
    ax.set_xlabel("render agents (SIMULATED)")
    ax.set_ylabel("makespan / ideal")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"Simulated rendering phase, level 3, costs at {results.get('sim_spp')} spp")
    v = results["validation"]
    for agents, marker in ((1, "s"), (2, "^")):
        mine = [x for x in v if x["agents"] == agents]
        bx.plot([x["real_rendering"] for x in mine], [x["predicted"] for x in mine], marker,
                label=f"{agents} agent{'s' if agents > 1 else ''}: real run vs simulated")
    lo = min(min(x["real_rendering"], x["predicted"]) for x in v) * 0.8
    hi = max(max(x["real_rendering"], x["predicted"]) for x in v) * 1.2
    bx.plot([lo, hi], [lo, hi], "k--", label="prediction = real")
    bx.set_xscale("log")
    bx.set_yscale("log")
    bx.set_xlabel("real rendering phase (s)")
    bx.set_ylabel("simulated from the run's T_real and traced latencies (s)")
    bx.grid(True, which="both", alpha=0.3)
    bx.legend(fontsize=8)
    bx.set_title("Validation against real runs (1 and 2 agents)")
    path = folder / f"{prefix}scaling{suffix}.png"
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    written.append(path)
    return written


def main() -> int:
    """Print the tables and redraw the plots of a results file: report_tables.py RESULTS.json [PLOTS]"""
    import json
    import sys

    from plain_curve import CurvePoint, error_at_time, time_at_error

    from paper_tables import cells

    path = Path(sys.argv[1])
    results = json.loads(path.read_text())
    if "rule_sets" in results:      # a run of issue 10's script: its cells again from its runs
        results["cells"] = cells(results["runs"], results["scene"]["width"], results["scene"]["height"])
    curve = [CurvePoint(**{**p, "seconds_all": tuple(p["seconds_all"])}) for p in results["plain_curve"]]
    results["equal_time"] = equal_time_rows(results["cells"], curve, error_at_time, time_at_error,
                                            tuple(rule_sets(results)))
    results["overhead"] = [overhead_breakdown(r) for r in (results["long_runs"] or results["runs"][-1:])]
    results["long_comparison"] = long_run_comparison(results)
    path.write_text(json.dumps(results, indent=1, default=float))
    print_all(results, print)
    folder = Path(sys.argv[2]) if len(sys.argv) > 2 else Path(__file__).resolve().parent.parent / "docs"
    prefix = "bench-" if "before" not in results else "bench-paper-"
    for path in plot_all(results, folder, prefix=prefix):
        print("wrote", path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
