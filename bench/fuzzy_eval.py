"""Time per evaluation of the 28-rule path-tracing set: stock scikit-fuzzy against the engine.

    .venv/bin/python bench/fuzzy_eval.py [--single 300] [--stock 60] [--batch 2000] [--seed 1]

Rows, all on the same random tasks (uniform C, Nd, Op; S log-uniform over 1 px .. 1 Mpx):

- stock, new simulation:  ControlSystemSimulation built per evaluation (the tutorials' way);
- stock, reused simulation: one ControlSystemSimulation, plain ControlSystem (rule order
  re-derived on every access);
- engine.evaluate: one task at a time through scikit-fuzzy, rule order cached, one simulation;
- engine.evaluate_many: all tasks in one call (vectorised numpy, same arithmetic).

Times are medians of per-call wall times (batch: total / tasks). The last columns give the
largest difference of the outputs from stock's, and the goal (<= 2 ms single, 10x stock).
"""

from __future__ import annotations

import argparse
import gc
import statistics
import sys
import time
import tracemalloc
import warnings

import numpy as np


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--single", type=int, default=300, help="tasks for engine.evaluate")
    parser.add_argument("--stock", type=int, default=60, help="tasks for stock scikit-fuzzy")
    parser.add_argument("--batch", type=int, default=2000, help="tasks for evaluate_many")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args(argv)
    warnings.simplefilter("ignore", DeprecationWarning)  # skfuzzy 0.5.0 on numpy 2.4

    from skfuzzy import control

    from magarro.rules.engine import FuzzyEngine, _build_simulation
    from magarro.rules.expert import PATHTRACING_RULES

    engine = FuzzyEngine.from_file(PATHTRACING_RULES)
    rng = np.random.default_rng(args.seed)
    count = max(args.single, args.stock, args.batch)
    tasks = [{"C": float(rng.uniform()), "Nd": float(rng.uniform()),
              "S": float(10 ** rng.uniform(0, 6)), "Op": float(rng.uniform(0, 4))}
             for _ in range(count)]
    rules = list(_build_simulation(engine.rule_set, 101).ctrl.rules)  # same skfuzzy Rule objects
    stock_system = control.ControlSystem(rules)

    def stock_reused():
        simulation = control.ControlSystemSimulation(stock_system)  # defaults

        def run(task):
            simulation.inputs(task)
            simulation.compute()
            return dict(simulation.output)
        return run

    def stock_new(task):
        simulation = control.ControlSystemSimulation(stock_system)
        simulation.inputs(task)
        simulation.compute()
        return dict(simulation.output)

    reference = {}
    rows = []
    for name, run, n in [("stock, new simulation", stock_new, args.stock),
                         ("stock, reused simulation", stock_reused(), args.stock)]:
        times, outputs = _time_each(run, tasks[:n])
        reference.setdefault("outputs", outputs)
        rows.append((name, n, statistics.median(times), _diff(outputs, reference["outputs"])))

    times, outputs = _time_each(lambda t: dict(engine.evaluate(t).outputs), tasks[:args.single])
    single = statistics.median(times)
    rows.append(("engine.evaluate (single)", args.single, single,
                 _diff(outputs[:args.stock], reference["outputs"])))
    engine.evaluate_many(tasks[:10])  # warm
    start = time.perf_counter()
    batch = engine.evaluate_many(tasks[:args.batch])
    per_task = (time.perf_counter() - start) / args.batch
    rows.append(("engine.evaluate_many (batch)", args.batch, per_task,
                 _diff([dict(b.outputs) for b in batch[:args.stock]], reference["outputs"])))

    stock = rows[1][2]
    print(f"28-rule path-tracing set, scikit-fuzzy 0.5.0, numpy {np.__version__}, "
          f"Python {sys.version.split()[0]}")
    print(f"{'path':32} {'tasks':>6} {'ms/eval':>9} {'vs stock':>9} {'max |diff|':>11}")
    for name, n, seconds, diff in rows:
        print(f"{name:32} {n:6d} {seconds * 1e3:9.3f} {stock / seconds:8.1f}x {diff:11.1e}")

    # memory: a new simulation per evaluation leaks; the engine's reused one levels off
    stock_leak = _growth(stock_new, tasks[:args.stock]) / args.stock
    loop = (tasks * 10)[:3000]
    engine_total = _growth(engine.evaluate, loop)
    print(f"memory: stock, new simulation: +{stock_leak / 1024:.1f} KiB per evaluation; "
          f"engine.evaluate: +{engine_total / 1024:.1f} KiB in all over {len(loop)} evaluations")
    ok = single <= 2e-3 and stock / single >= 10
    print(f"goal (single <= 2 ms and >= 10x stock reused): {'met' if ok else 'NOT met'}"
          f" (single {single * 1e3:.2f} ms, {stock / single:.1f}x; batch {per_task * 1e3:.3f} ms,"
          f" {stock / per_task:.0f}x)")
    return 0


def _time_each(run, tasks):
    run(tasks[0])  # warm
    times, outputs = [], []
    for task in tasks:
        start = time.perf_counter()
        outputs.append(run(task))
        times.append(time.perf_counter() - start)
    return times, outputs


def _growth(run, tasks) -> float:
    gc.collect()
    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    for task in tasks:
        run(task)
    gc.collect()
    grown = tracemalloc.get_traced_memory()[0] - before
    tracemalloc.stop()
    return grown


def _diff(outputs, reference) -> float:
    return max(abs(float(a[k]) - float(b[k])) for a, b in zip(outputs, reference) for k in b)


if __name__ == "__main__":
    sys.exit(main())
