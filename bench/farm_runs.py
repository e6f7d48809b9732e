"""Real runs through the agents: one RenderFarm per agent count, many works, and their traces.

`run_sweep` starts `RenderFarm(agents=n)` and a `RenderClient` of it (embedded XMPP server, AMS, DF, Repository,
Blackboard, Analyst, Master in this process; n render agent processes with cores/n drjit threads
each), renders one warm-up work (kernels compile, the agents benchmark themselves), then each
configuration `repeats` times, interleaved, each with a fresh work id (nothing reused). Per run
it keeps the Master's report, the error of the composed image against the reference, and the
slice of the ACL trace between request and result.

`trace_overheads` (pure) reads one work's trace records and report: messages sent, per task the
auction gap (an agent's accept-proposal received minus its previous tile-result sent, or the
work's first cfp for its first task) and the in-agent time beyond rendering (tile-result sent
minus accept-proposal received minus T_real: fuzzy rules, tile upload, Blackboard write).
"""

from __future__ import annotations

import asyncio
import json
import os
import re
import signal
import statistics
import tempfile
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

from magarro.ontology.rendering import pass_row_id, split_row_id

TASK_ID = re.compile(r'"task-id":"([^"]+)"')
WORK_ID = re.compile(r'"work-id":"([^"]+)"')
PASS_INDEX = re.compile(r'"pass-index":(\d+)')
# The report's figures of the render path kept per run (agents/master_report._render_path).
RENDER_PATH = ("rules", "biased", "composition", "band_seconds", "estimated_relmse", "pilot",
               "allocation", "kernels", "top_up_passes", "rendered_samples", "split_by_samples")


@dataclass(frozen=True, kw_only=True)
class Config:
    level: int
    opt: str
    rules: str = "paper"     # the paper's tables; "samples": the default rule set

    @property
    def key(self) -> str:
        return f"L{self.level}-{self.opt}" + ("" if self.rules == "paper" else f"-{self.rules}")


def row_of(content: str) -> str | None:
    """The task row (task id, or `TASK:pK` for a top-up pass) a message's content is about."""
    task = TASK_ID.search(content)
    if not task:
        return None
    base, pass_index = split_row_id(task[1])
    given = PASS_INDEX.search(content)
    return pass_row_id(base, int(given[1]) if given else pass_index)


def trace_overheads(records: list[dict], report: dict) -> dict:
    """Message counts and per-task auction/agent overheads of one work (see module doc)."""
    work_id = report["work_id"]
    t_real = {pass_row_id(t["task"], t.get("pass", 0)): t["t_real"] for t in report["per_task"]
              if not t.get("reused")}
    sends = [r for r in records if r.get("event") == "send"]
    mine = [r for r in records if (WORK_ID.search(r.get("content", "")) or [None, None])[1] == work_id]
    cfps = sorted(r["t"] for r in mine if r["event"] == "send" and r["performative"] == "cfp")
    accepts: dict[str, list[tuple[float, str]]] = {}
    results: dict[str, list[tuple[float, str]]] = {}
    for r in mine:
        if r.get("protocol") != "fipa-contract-net":
            continue
        task = row_of(r.get("content", ""))
        if task is None:
            continue
        if r["event"] == "recv" and r["performative"] == "accept-proposal":
            accepts.setdefault(r["agent"], []).append((r["t"], task))
        elif r["event"] == "send" and r["performative"] == "inform":
            results.setdefault(r["agent"], []).append((r["t"], task))
    gaps, extra = [], []
    for agent, acc in accepts.items():
        acc.sort()
        res = sorted(results.get(agent, []))
        done_at = {task: t for t, task in res}
        previous = cfps[0] if cfps else None
        for t, task in acc:
            if previous is not None:
                gaps.append(t - previous)
            if task in done_at and task in t_real:
                extra.append(done_at[task] - t - t_real[task])
            previous = done_at.get(task, previous)
    tasks = max(1, len(report["per_task"]))
    return {
        "messages": len(sends), "messages_per_task": len(sends) / tasks,
        "by_protocol": _count(sends, "protocol"),
        "auction_gap_s": _stats(gaps), "agent_extra_s": _stats(extra),
        "auction_gap_total_s": sum(gaps), "agent_extra_total_s": sum(extra),
    }


def _count(records, field) -> dict:
    out: dict[str, int] = {}
    for r in records:
        out[r.get(field) or "-"] = out.get(r.get(field) or "-", 0) + 1
    return out


def _stats(values: list[float]) -> dict:
    if not values:
        return {"n": 0, "median": None, "mean": None, "max": None}
    return {"n": len(values), "median": statistics.median(values), "mean": statistics.fmean(values),
            "max": max(values)}


def process_cpu_seconds(pid: int) -> float:
    """User and system CPU time of a live process and its waited-for children (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    # fields after the command name: state is index 0, so utime..cstime (stat 14-17) are 11-14
    return sum(int(f) for f in fields[11:15]) / os.sysconf("SC_CLK_TCK")


def farm_cpu_seconds(farm) -> float:
    """CPU seconds so far of the farm's render agent processes and of this process (the XMPP
    server, the services, the Analyst and the Master run here)."""
    return time.process_time() + sum(process_cpu_seconds(p.pid) for _, p in farm.agent_processes())


def _read_trace(path: Path, offset: int) -> tuple[list[dict], int]:
    if not path or not Path(path).is_file():
        return [], offset
    with open(path, "rb") as f:
        f.seek(offset)
        data = f.read()
    end = data.rfind(b"\n") + 1
    records = []
    for line in data[:end].splitlines():
        try:
            records.append(json.loads(line))
        except ValueError:
            continue
    return records, offset + end


async def _sweep_one(agents: int, configs: list[Config], *, scene: str, width: int, height: int, spp: int,
                     max_depth: int, tasks: int, repeats: int, reference, runs_root: Path, log,
                     warmup: bool = True) -> list[dict]:
    from magarro.agents.farm import RenderFarm
    from magarro.agents.scene_package import pack_scene
    from magarro.ontology.rendering import Level, Rules, WorkRequest, WorkResult
    from magarro.render.image_io import read_exr
    from magarro.render.metrics import error_report
    from magarro.scenes import Baseline

    out: list[dict] = []
    cold: list[dict] = []
    started = time.perf_counter()
    async with RenderFarm(agents=agents, runs_root=runs_root) as farm, farm.client() as client:
        startup = time.perf_counter() - started
        log(f"  farm with {agents} agent processes up in {startup:.1f}s (run folder {farm.info.run_dir})")
        blob = await client.store(pack_scene(scene, width=width, height=height,
                                           baseline=Baseline(spp=spp, max_depth=max_depth)))
        offset = 0
        # warm-up: one pass over the configurations, timed but not counted (each new crop
        # compiles a kernel once per process, then drjit's disk cache serves it)
        plan = [(None, c) for c in configs] * warmup + [(r, c) for r in range(repeats) for c in configs]
        for repeat, config in plan:
            work = WorkRequest(work_id=f"bench-{uuid.uuid4().hex[:12]}", scene=blob, scene_name=scene,
                               level=config.level, tasks=tasks, optimisation=Level(config.opt), spp=spp,
                               max_depth=max_depth, rules=Rules(config.rules))
            t0, c0 = time.perf_counter(), farm_cpu_seconds(farm)
            outcome = await client.render(work, timeout=900)
            seconds, cpu = time.perf_counter() - t0, farm_cpu_seconds(farm) - c0
            if not outcome.ok or not isinstance(outcome.content, WorkResult):
                raise RuntimeError(f"work {work.work_id} ({config.key}, {agents} agents) failed: "
                                   f"{outcome.kind} {getattr(outcome.content, 'reason', outcome.reason)}")
            result = outcome.content
            report = json.loads(await client.fetch(result.report))
            await asyncio.sleep(0.3)        # let the last trace records land
            records, offset = _read_trace(farm.info.trace_path, offset)
            if repeat is None:
                log(f"  warm-up {config.key}: {seconds:.1f}s (not counted)")
                cold.append({"agents": agents, "config": config.key, "seconds": seconds})
                continue
            error = None
            if reference is not None:
                with tempfile.TemporaryDirectory() as tmp:
                    path = Path(tmp) / "image.exr"
                    path.write_bytes(await client.fetch(result.image_exr))
                    image = read_exr(path)
                error = (await asyncio.to_thread(error_report, reference, image)).as_dict()
            row = {"agents": agents, "config": config.key, "level": config.level, "opt": config.opt,
                   "repeat": repeat, "seconds": seconds, "cpu_seconds": cpu,
                   "master_seconds": report["total_seconds"],
                   "phases": report["phases_seconds"], "error": error, "farm_startup_s": startup,
                   "rules": config.rules,
                   "per_task": [{k: t.get(k, 0) for k in ("task", "pass", "agent", "t_est", "t_real", "spp",
                                                          "max_depth", "band", "rect", "C")}
                                for t in report["per_task"]],
                   "render_path": {k: report.get(k) for k in RENDER_PATH},
                   "auction_rounds": report["auction_rounds"], "trace": trace_overheads(records, report),
                   "cold_seconds": next((c["seconds"] for c in cold if c["config"] == config.key), None)}
            out.append(row)
            err = f", relMSE {error['relmse']:.4g} FLIP {error['flip']:.4g}" if error else ""
            log(f"  {agents} agents {config.key} #{repeat}: {seconds:.2f}s (CPU {cpu:.2f}s) "
                f"(rendering {report['phases_seconds'].get('rendering', 0):.2f}s){err}")
    return out


def run_sweep(agent_counts, configs, **kwargs) -> list[dict]:
    import uvloop

    async def guarded(n):
        # SIGTERM/SIGINT cancel the sweep, so the farm stops its agent processes and server
        task = asyncio.current_task()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, task.cancel)
        return await _sweep_one(n, configs, **kwargs)

    rows = []
    for n in agent_counts:
        rows += uvloop.run(guarded(n))
    return rows
