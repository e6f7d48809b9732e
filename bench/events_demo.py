"""The `make demo` render, this checkout against another (e.g. main before events replaced polls).

    git worktree add /tmp/base main
    .venv/bin/python bench/events_demo.py --base /tmp/base --repeats 3

Runs the demo's `magarro render` (hetero, 160x120, 64 spp, 16 tasks, 2 agents) alternately with
this checkout's code and the base's (the same virtual environment; the base's packages are put
first on PYTHONPATH, for the render agent processes too), and prints per run and as medians:
the wall time of the command, the CPU time of the command and its children (user + system),
the render's own phases from its report, and the messages of its trace, in all and by kind
(the DF searches, the Blackboard queries and progress informs).
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]
PACKAGES = ("platform", "agents", "ontology", "rules", "scenes", "render")
DEMO = ["render", "hetero", "--agents", "2", "--width", "160", "--height", "120", "--spp", "64",
        "--max-depth", "8", "--tasks", "16", "--level", "3", "--opt", "N"]
KINDS = {"DF searches": ("request", "search"), "Blackboard queries": ("query-ref", "bb-query"),
         "progress informs": ("inform", "bb-progress")}


def shadow(base: Path, folder: Path) -> Path:
    """A folder whose `magarro` package is the base checkout's (symlinks), for PYTHONPATH."""
    package = folder / "magarro"
    package.mkdir(parents=True)
    (package / "__init__.py").write_text("")
    for name in PACKAGES:
        (package / name).symlink_to(base / name)
    return folder


def messages(trace: Path) -> collections.Counter:
    counts: collections.Counter = collections.Counter()
    for line in trace.read_text().splitlines():
        record = json.loads(line)
        if record.get("event") != "send":
            continue
        term = re.search(r'"@type":\s*"([a-z0-9-]+)"', record.get("content") or "")
        counts[(record["performative"], term[1] if term else "")] += 1
    return counts


def run_once(label: str, pythonpath: str | None, folder: Path) -> dict:
    out = folder / f"{label}-{time.monotonic_ns()}"
    out.mkdir()
    env = dict(os.environ)
    if pythonpath:
        env["PYTHONPATH"] = pythonpath
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "magarro.agents.cli", *DEMO, "-o",
                           str(out / "hetero.png")], cwd=out, env=env, capture_output=True,
                          text=True)
    wall = time.perf_counter() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        raise SystemExit(f"{label}: exit {done.returncode}\n{done.stderr[-2000:]}")
    report = json.loads((out / "hetero.json").read_text())
    counts = messages(out / "hetero.trace.jsonl")
    return {"wall": wall, "cpu": (after.ru_utime - before.ru_utime)
            + (after.ru_stime - before.ru_stime),
            "phases": report["phases_seconds"], "messages": sum(counts.values()),
            **{kind: counts[key] for kind, key in KINDS.items()}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", type=Path, required=True, help="the checkout to compare with")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="events-demo-") as tmp:
        folder = Path(tmp)
        base_path = str(shadow(args.base.resolve(), folder / "base-packages"))
        results: dict[str, list[dict]] = {"base": [], "this": []}
        for i in range(args.repeats):
            for label, path in (("base", base_path), ("this", None)):
                result = run_once(label, path, folder)
                results[label].append(result)
                phases = " ".join(f"{k} {v:.2f}" for k, v in result["phases"].items())
                print(f"run {i + 1} {label}: wall {result['wall']:.2f} s, cpu {result['cpu']:.2f}"
                      f" s, {result['messages']} messages ({phases})", flush=True)
        for label, runs in results.items():
            med = {k: statistics.median(r[k] for r in runs)
                   for k in ("wall", "cpu", "messages", *KINDS)}
            rendering = statistics.median(r["phases"].get("rendering", 0.0) for r in runs)
            kinds = ", ".join(f"{k} {med[k]:.0f}" for k in KINDS)
            print(f"median {label}: wall {med['wall']:.2f} s, cpu {med['cpu']:.2f} s, rendering "
                  f"phase {rendering:.2f} s, {med['messages']:.0f} messages ({kinds})")


if __name__ == "__main__":
    main()
