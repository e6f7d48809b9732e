"""MAgarRO against plain Mitsuba at equal wall time (issue 10's "Must show").

    .venv/bin/python bench/equal_time.py [--scenes hetero cornell] [--width 640 --height 480]
                                         [--spp 256] [--repeats 3] [--out bench/results]
    .venv/bin/python bench/equal_time.py --long     # issue 10's "render of a minute or more"

`--long` is `--spp 1024 --reference-spp 4096 --no-curve`: at 640x480 plain's render takes 100 s
(hetero) and 68 s (cornell) on 2 quiet cores here (4x run C's 256-spp times), and the cached
4096-spp references of the default case serve (their own error a quarter of plain's). The
summary then checks the issue's goal for it: everything but rendering at most 3% of the wall.

Per scene, in one process and one run, interleaved, `repeats` times:

- plain Mitsuba: `mi.render` of the whole image at `spp` samples with all the threads the two
  agents have together (2 here), scene loaded and kernel compiled beforehand (the case most
  favourable to plain Mitsuba); its wall time T is this repeat's budget;
- MAgarRO: a work with `--time T` on a served farm that is already up (2 render agent
  processes, one thread each: the same total threads), measured from the work-request to the
  composed image (analysis, scene fetch and load in the agents, kernel compile, pilot, auction,
  rendering, composition: everything but the farm's start-up, which is printed as the cold
  figure).

Errors are relMSE against a reference rendered here with `--reference-spp` samples (4x `--spp`
unless given; cached under --out/cache; through the pixel
kernel, whose own estimated error is printed: it adds to both sides, so the raw ratio is pulled
towards 1; the "corrected" ratio takes it off). Prints medians, then per scene the line
`equal-time ratio SCENE X.XX` (medians of MAgarRO's relMSE over plain's, raw), and for the
longest MAgarRO run the rendered cost per sample against plain's (agent-seconds of pilot and
tasks over their samples, against plain's thread-seconds over its samples), `overhead X.X%`
(wall time the agents were not rendering: 1 - (pilot + tasks' render seconds) / (agents x
wall)) and `kernels per agent N` (kernels built: drjit's kernel history, memory-cache hits left out).
Writes JSON rows and an error-against-time plot (plain's curve at 1/8..1x the samples, MAgarRO's
points) under --out.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import signal
import statistics
import tempfile
import time
import uuid
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _cpu_seconds(pids) -> float:
    """User + system CPU seconds of these processes so far (Linux /proc), 0 for one gone."""
    tick = os.sysconf("SC_CLK_TCK")
    total = 0.0
    for pid in pids:
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        total += (int(fields[11]) + int(fields[12])) / tick
    return total


def _reference(name, width, height, spp, max_depth, cache: Path):
    from magarro.ontology.rectangle import Rectangle
    from magarro.render.sample_sums import estimated_relmse, resolve
    from magarro.render.scene import load_scene
    from magarro.scenes import Baseline

    path = cache / f"ref8-{name}-{width}x{height}-{spp}-d{max_depth}.npy"
    scene = load_scene(name, width=width, height=height, baseline=Baseline(spp=spp, max_depth=max_depth))
    if path.is_file():
        data = np.load(path)
    else:
        data = scene.render_sums([Rectangle(0, 0, width, height)], spp=spp, seed=12345,
                                 max_depth=max_depth, rr_depth=scene.baseline.rr_depth).data
        cache.mkdir(parents=True, exist_ok=True)
        np.save(path, data)
    own = estimated_relmse(data)
    return resolve(data), own


async def _scene_runs(name, args, log) -> dict:
    import drjit as dr

    from magarro.agents.farm import RenderFarm
    from magarro.agents.scene_package import pack_scene
    from magarro.ontology.rendering import Level, WorkRequest, WorkResult
    from magarro.render.image_io import read_exr
    from magarro.render.metrics import relmse
    from magarro.render.scene import load_scene
    from magarro.scenes import Baseline

    baseline = Baseline(spp=args.spp, max_depth=args.max_depth)
    threads = 2
    t0 = time.perf_counter()
    reference_spp = args.reference_spp or 4 * args.spp
    reference, ref_error = await asyncio.to_thread(
        _reference, name, args.width, args.height, reference_spp, args.max_depth, args.out / "cache")
    log(f"{name}: reference {reference_spp} spp ({time.perf_counter() - t0:.0f}s), its own "
        f"estimated relMSE {ref_error:.3g}")
    scene = load_scene(name, width=args.width, height=args.height, baseline=baseline)
    rows = {"scene": name, "plain": [], "magarro": [], "curve": [], "reference_error": ref_error}
    started = time.perf_counter()
    async with RenderFarm(agents=2, threads=threads, runs_root=args.out / "runs") as farm, \
            farm.client() as client:
        rows["farm_startup_s"] = time.perf_counter() - started
        log(f"{name}: farm up in {rows['farm_startup_s']:.1f}s (cold start, not in the budget)")
        blob = await client.store(pack_scene(name, width=args.width, height=args.height,
                                             baseline=baseline))

        def plain(spp, seed):
            dr.set_thread_count(threads)
            t = time.perf_counter()
            c = time.process_time()
            image = scene.render(spp=spp, max_depth=args.max_depth, seed=seed)
            return image, time.perf_counter() - t, time.process_time() - c

        await asyncio.to_thread(plain, 1, 0)          # compile plain's kernel: not timed
        for repeat in range(args.repeats):
            image, seconds, cpu = await asyncio.to_thread(plain, args.spp, 100 + repeat)
            err = relmse(reference, image)
            rows["plain"].append({"seconds": seconds, "cpu": cpu, "relmse": err})
            log(f"{name} #{repeat}: plain {args.spp} spp {seconds:.2f}s (cpu {cpu:.1f}s) relMSE {err:.4g}")
            work = WorkRequest(work_id=f"eq-{uuid.uuid4().hex[:12]}", scene=blob, scene_name=name,
                               level=3, tasks=args.tasks, optimisation=Level.VS, spp=args.spp,
                               max_depth=args.max_depth, time_budget=seconds)
            pids = [p.pid for _, p in farm.agent_processes()]
            cpu0, own0 = _cpu_seconds(pids), time.process_time()
            t = time.perf_counter()
            outcome = await client.render(work, timeout=20 * seconds + 600)
            wall = time.perf_counter() - t
            # the agents' processes and this one (Master, Analyst, services): all of MAgarRO
            cpu_m = _cpu_seconds(pids) - cpu0 + time.process_time() - own0
            if not outcome.ok or not isinstance(outcome.content, WorkResult):
                raise RuntimeError(f"{name}: work failed: {outcome.kind} {outcome.reason}")
            report = json.loads(await client.fetch(outcome.content.report))
            with tempfile.TemporaryDirectory() as tmp:
                path = Path(tmp) / "image.exr"
                path.write_bytes(await client.fetch(outcome.content.image_exr))
                mine = await asyncio.to_thread(read_exr, path)
            err_m = relmse(reference, mine)
            agents = max(1, len(report["agents"]))
            rendered = sum(t["t_real"] for t in report["per_task"]) + (report.get("pilot") or {}).get("seconds", 0)
            overhead = 1 - rendered / (agents * wall)
            kernels = max((report.get("kernels") or {"-": 0}).values())
            pilot = report.get("pilot") or {}
            samples = (report.get("rendered_samples") or 0) + (pilot.get("spp", 0) * args.width * args.height
                                                               if pilot.get("added") else 0)
            # seconds per sample of the agents (1 thread each) over plain's (2 threads)
            cost_ratio = (rendered / max(samples, 1)) / (seconds * threads / (args.spp * args.width * args.height))
            rows["magarro"].append({"seconds": wall, "budget": seconds, "relmse": err_m,
                                    "cpu": cpu_m,
                                    "rendered_seconds": rendered, "samples_total": samples,
                                    "cost_ratio": cost_ratio,
                                    "estimated": report.get("estimated_relmse"),
                                    "overhead": overhead, "kernels": kernels,
                                    "phases": report["phases_seconds"],
                                    "timeline": _timeline_summary(report, wall),
                                    "top_up_passes": report.get("top_up_passes", 0),
                                    "pilot_spp": pilot.get("spp"),
                                    "events": report.get("events", [])[-8:],
                                    "samples": report.get("rendered_samples"),
                                    "intervals": (report.get("timeline") or {}).get("agents"),
                                    "tasks": [{k: t.get(k) for k in (
                                        "task", "pass", "agent", "spp", "t_est", "t_real",
                                        "predicted_s", "planned_s")} for t in report["per_task"]]})
            log(f"{name} #{repeat}: MAgarRO budget {seconds:.2f}s wall {wall:.2f}s relMSE {err_m:.4g} "
                f"(estimated {report.get('estimated_relmse') or float('nan'):.4g}) overhead "
                f"{100 * overhead:.1f}% kernels/agent {kernels} cpu {cpu_m:.1f}s cost/sample "
                f"x{cost_ratio:.2f} of plain's pilot {pilot.get('spp')} spp "
                f"phases {report['phases_seconds']}")
        for spp in sorted({max(1, args.spp // 8), max(1, args.spp // 4), max(1, args.spp // 2)}
                          if args.curve else ()):
            image, seconds, cpu = await asyncio.to_thread(plain, spp, 7 + spp)
            rows["curve"].append({"spp": spp, "seconds": seconds, "relmse": relmse(reference, image)})
    rows["curve"].append({"spp": args.spp, "seconds": statistics.median(p["seconds"] for p in rows["plain"]),
                          "relmse": statistics.median(p["relmse"] for p in rows["plain"])})
    return rows


def _timeline_summary(report, wall: float) -> dict | None:
    """Where the agents' wall time went (the report's timeline, summed over agents, seconds)
    and the end: from the last result to the image in the client's hands."""
    timeline = report.get("timeline")
    if not timeline:
        return None
    kinds: dict[str, float] = {}
    for figures in timeline["breakdown"].values():
        for kind, seconds in figures.items():
            kinds[kind] = kinds.get(kind, 0.0) + seconds
    end = timeline.get("rendering_end")
    if end is not None:
        kinds["end (all agents)"] = len(timeline["breakdown"]) * max(0.0, wall - end)
    kinds["master"] = {i["what"]: round(i["end"] - i["start"], 3) for i in timeline["master"]}
    kinds["agents"] = len(timeline["breakdown"])
    return kinds


def _print_timeline(run, log) -> None:
    summary = run.get("timeline")
    if not summary:
        return
    agents = max(1, summary["agents"])
    total = agents * run["seconds"]
    parts = ", ".join(f"{kind} {seconds:.2f}s ({100 * seconds / total:.1f}%)"
                      for kind, seconds in summary.items() if kind not in ("master", "agents"))
    log(f"timeline of the longest run (agent-seconds of {agents} x {run['seconds']:.2f}s): {parts}; "
        f"top-up passes {run.get('top_up_passes', 0)}; Master phases {summary['master']}")


def _plot(results, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(results), figsize=(5 * len(results), 4))
    for ax, r in zip(np.atleast_1d(axes), results):
        curve = sorted(r["curve"], key=lambda p: p["seconds"])
        ax.loglog([p["seconds"] for p in curve], [p["relmse"] for p in curve], "o-", label="plain Mitsuba")
        ax.loglog([m["seconds"] for m in r["magarro"]], [m["relmse"] for m in r["magarro"]], "s",
                  label="MAgarRO (--time = plain's)")
        ax.set_title(r["scene"])
        ax.set_xlabel("wall seconds")
        ax.set_ylabel("relMSE")
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)


def main() -> int:
    import uvloop

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", nargs="+", default=["hetero", "cornell"])
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--spp", type=int, default=256)
    parser.add_argument("--max-depth", type=int, default=8)
    parser.add_argument("--tasks", type=int, default=16)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--reference-spp", type=int, default=None,
                        help="samples of the reference (default 4x --spp; its own error adds to both "
                             "sides and pulls the raw ratio towards 1: 16x makes that 6%% of plain's)")
    parser.add_argument("--out", type=Path, default=ROOT / "bench" / "results")
    parser.add_argument("--no-curve", dest="curve", action="store_false",
                        help="skip plain's error-against-time curve (a quick run: no plot points)")
    parser.add_argument("--long", action="store_true",
                        help="the issue's long case: --spp 1024 --reference-spp 4096 --no-curve "
                             "(plain's render a minute or more at 640x480)")
    parser.add_argument("--summary", type=Path, metavar="JSON",
                        help="reprint the summary and redraw the plot of an earlier run")
    args = parser.parse_args()
    if args.long:
        args.spp, args.reference_spp, args.curve = 1024, args.reference_spp or 4096, False
    args.out.mkdir(parents=True, exist_ok=True)

    def log(line):
        print(line, flush=True)

    async def guarded(name):
        # SIGTERM/SIGINT cancel the run, so the farm stops its agent processes and server
        task = asyncio.current_task()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, task.cancel)
        return await _scene_runs(name, args, log)

    if args.summary:
        results = json.loads(args.summary.read_text())
    else:
        results = [uvloop.run(guarded(name)) for name in args.scenes]
        (args.out / "equal_time.json").write_text(json.dumps(results, indent=1))
    try:
        _plot(results, args.out / "equal_time.png")
    except ImportError as error:
        log(f"no plot: {error}")
    _summary(results, log)
    return 0


def _summary(results, log) -> None:
    longest = None
    for r in results:
        plain = statistics.median(p["relmse"] for p in r["plain"])
        mine = statistics.median(m["relmse"] for m in r["magarro"])
        ref = r["reference_error"]
        walls = [m["seconds"] / m["budget"] for m in r["magarro"]]
        log(f"{r['scene']}: plain median relMSE {plain:.4g} in {statistics.median(p['seconds'] for p in r['plain']):.2f}s; "
            f"MAgarRO {mine:.4g} in {statistics.median(m['seconds'] for m in r['magarro']):.2f}s "
            f"(wall/budget median {statistics.median(walls):.3f}, max {max(walls):.3f}); corrected "
            f"for the reference's own error: {max(mine - ref, 1e-12) / max(plain - ref, 1e-12):.2f}; "
            f"cold farm start {r['farm_startup_s']:.1f}s")
        for m in r["magarro"]:
            if longest is None or m["seconds"] > longest["seconds"]:
                longest = m
    for r in results:
        # relMSE x CPU seconds is what a sample costs in error, whatever the machine's load
        # (error falls as 1 / samples): MAgarRO's over plain's, medians of the repeats
        if all("cpu" in m for m in r["magarro"]):
            products = [(m["relmse"] * m["cpu"]) / (p["relmse"] * p["cpu"])
                        for m, p in zip(r["magarro"], r["plain"])]
            log(f"{r['scene']}: error x CPU time, MAgarRO over plain: median "
                f"{statistics.median(products):.2f} (each repeat: "
                f"{', '.join(f'{x:.2f}' for x in products)})")
    for r in results:
        # each run: how much of its budget it used, and its overhead (the goals: 0.98-1.00;
        # at most 3% of a render of a minute or more)
        for i, m in enumerate(r["magarro"]):
            log(f"{r['scene']} #{i}: wall/budget {m['seconds'] / m['budget']:.3f} "
                f"({m['seconds']:.2f} / {m['budget']:.2f} s), overhead {100 * m['overhead']:.1f}%")
    for r in results:
        plain = statistics.median(p["relmse"] for p in r["plain"])
        mine = statistics.median(m["relmse"] for m in r["magarro"])
        log(f"equal-time ratio {r['scene']} {mine / plain:.2f}")
    _print_timeline(longest, log)
    log(f"rendered cost per sample {longest['cost_ratio']:.2f}x one full-image render's")
    minute = " (a render of a minute or more: goal at most 3%)" if longest["seconds"] >= 60 else ""
    log(f"overhead {100 * longest['overhead']:.1f}%{minute}")
    # the most any agent built in any work: the first work of each scene is a cold one
    log(f"kernels per agent {max(m['kernels'] for r in results for m in r['magarro'])}")


if __name__ == "__main__":
    raise SystemExit(main())
