"""Scaling beyond this machine: a discrete-event simulation of the render farm's schedule.

    .venv/bin/python bench/scaling_sim.py [bench/results/paper_tables.json] [--speed-spread 4]

The model, all of it here (pure, no Mitsuba, no SPADE; `simulate` is tested in tests/bench/):

- A task has a `cost` (seconds on a speed-1 agent, measured) and an `estimate` (what the Master
  and the agents know before rendering: the importance map's predicted cost or the profiled T_est).
- An agent has a `speed` (a task takes cost / speed) and may fail at `fails_at` seconds: a task it
  holds then goes back to the pool `detect_s` later (the Master's result timeout or liveness
  check), and the agent never returns.
- `policy="largest-first"` is MAgarRO's auction: an idle agent gets the open task with the
  largest estimate (agents bid for the most complex open tasks). `policy="fifo"` is the pull
  model of Mitsuba 0.6's network renderer or Flamenco: an idle worker takes the next tile in
  order. Agents free at the same instant are served fastest first.
- Every task costs `dispatch_s` before rendering (auction round: cfp, propose, accept-proposal,
  Blackboard writes) and `report_s` after it (tile stored in the Repository, inform): the
  measured message latencies, taken from a real run's trace.

`simulate` returns the makespan (the rendering phase), the ideal (total cost / total speed) and
the assignments. `main` reads the level-3 task sets (measured costs at `sim_spp`) and the traced
overheads that `bench/paper_tables.py` saved, and prints the predicted makespan for 1 to 64
agents: homogeneous, heterogeneous, and with a quarter of the agents failing at half time
(paper_tables.py prints the same table from the cost model for every set, and its validation
against the real runs; here the 16-task set holds the directly measured tile times).
"""

from __future__ import annotations

import argparse
import heapq
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

POLICIES = ("largest-first", "fifo")


@dataclass(frozen=True, kw_only=True)
class SimTask:
    id: str
    cost: float
    estimate: float

    def __post_init__(self) -> None:
        for name in ("cost", "estimate"):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"task {self.id}: {name} must be finite and >= 0, got {value}")


@dataclass(frozen=True, kw_only=True)
class SimAgent:
    name: str
    speed: float = 1.0
    fails_at: float | None = None

    def __post_init__(self) -> None:
        if not math.isfinite(self.speed) or self.speed <= 0:
            raise ValueError(f"agent {self.name}: speed must be finite and > 0, got {self.speed}")
        if self.fails_at is not None and not (math.isfinite(self.fails_at) and self.fails_at >= 0):
            raise ValueError(f"agent {self.name}: fails_at must be finite and >= 0, got {self.fails_at}")


@dataclass(frozen=True, kw_only=True)
class Overheads:
    dispatch_s: float = 0.0
    report_s: float = 0.0
    detect_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ("dispatch_s", "report_s", "detect_s"):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"{name} must be finite and >= 0, got {value}")


@dataclass(frozen=True, kw_only=True)
class Assignment:
    task: str
    agent: str
    start: float
    end: float
    completed: bool


@dataclass(frozen=True, kw_only=True)
class Schedule:
    makespan: float
    ideal: float
    assignments: tuple[Assignment, ...]
    failed_agents: tuple[str, ...] = field(default=())

    @property
    def ratio(self) -> float:
        """Makespan over the ideal (total cost / total speed); 1 is perfect."""
        return self.makespan / self.ideal if self.ideal > 0 else 1.0

    @property
    def retried(self) -> int:
        return sum(1 for a in self.assignments if not a.completed)


class SimulationError(ValueError):
    """The work cannot finish (every agent failed with tasks left)."""


def simulate(tasks: list[SimTask] | tuple[SimTask, ...], agents: list[SimAgent] | tuple[SimAgent, ...], *,
             policy: str = "largest-first", overheads: Overheads = Overheads()) -> Schedule:
    if policy not in POLICIES:
        raise ValueError(f"policy must be one of {POLICIES}, got {policy!r}")
    if not agents:
        raise ValueError("at least one agent is needed")
    if len({a.name for a in agents}) != len(agents):
        raise ValueError("agent names must be unique")
    if len({t.id for t in tasks}) != len(tasks):
        raise ValueError("task ids must be unique")
    speed = {a.name: a.speed for a in agents}
    fails = {a.name: a.fails_at for a in agents}
    ideal = sum(t.cost for t in tasks) / sum(speed.values())
    order = {t.id: i for i, t in enumerate(tasks)}
    pool: list[SimTask] = list(tasks)
    # events: (time, kind, -speed, seq, agent, task); kind 0: a failed agent's task returns to
    # the pool, 1: an agent finishes a task, 2: an agent is free at the start
    events: list[tuple[float, int, float, int, str, SimTask | None]] = []
    seq = 0
    for a in agents:
        heapq.heappush(events, (0.0, 2, -a.speed, seq, a.name, None))
        seq += 1
    idle: list[str] = []
    assignments: list[Assignment] = []
    failed: list[str] = []
    done = 0
    makespan = 0.0

    def pick() -> SimTask:
        if policy == "fifo":
            best = min(pool, key=lambda t: order[t.id])
        else:
            best = max(pool, key=lambda t: (t.estimate, -order[t.id]))
        pool.remove(best)
        return best

    def give_work(now: float, name: str) -> None:
        nonlocal seq
        fail = fails[name]
        if fail is not None and fail <= now:
            failed.append(name)
            return
        if not pool:
            idle.append(name)
            return
        task = pick()
        begin = now + overheads.dispatch_s
        end = begin + task.cost / speed[name] + overheads.report_s
        if fail is not None and fail < end:
            assignments.append(Assignment(task=task.id, agent=name, start=begin, end=fail, completed=False))
            failed.append(name)
            heapq.heappush(events, (fail + overheads.detect_s, 0, 0.0, seq, name, task))
        else:
            assignments.append(Assignment(task=task.id, agent=name, start=begin, end=end, completed=True))
            heapq.heappush(events, (end, 1, -speed[name], seq, name, task))
        seq += 1

    while events:
        now, kind, _, _, name, task = heapq.heappop(events)
        if kind == 0:
            pool.append(task)
            waiting, idle[:] = sorted(idle, key=lambda n: -speed[n]), []
            for agent in waiting:
                give_work(now, agent)
            continue
        if kind == 1:
            done += 1
            makespan = max(makespan, now)
        give_work(now, name)
    if done < len(tasks):
        raise SimulationError(f"{len(tasks) - done} of {len(tasks)} tasks left and every agent failed")
    return Schedule(makespan=makespan, ideal=ideal, assignments=tuple(assignments),
                    failed_agents=tuple(dict.fromkeys(failed)))


def main() -> int:
    parser = argparse.ArgumentParser(description="simulated makespan for 1 to 64 agents")
    parser.add_argument("results", type=Path, nargs="?",
                        default=Path(__file__).resolve().parent / "results" / "paper_tables.json")
    parser.add_argument("--speed-spread", type=float, default=4.0, help="fastest / slowest agent")
    parser.add_argument("--detect", type=float, default=2.0, help="seconds to notice a failed agent")
    args = parser.parse_args()
    if args.speed_spread < 1 or not math.isfinite(args.speed_spread):
        parser.error("--speed-spread must be >= 1")
    results = json.loads(args.results.read_text())
    sets = {}
    for key, rows in results["task_sets_at_sim_spp"].items():
        if key.startswith("level 3"):
            tasks = [SimTask(id=str(i), cost=c, estimate=e) for i, c, e in rows]
            sets[len(tasks)] = tasks
    o = results["overheads_model"]
    overheads = Overheads(dispatch_s=o["dispatch_s"], report_s=o["report_s"])
    print(f"level-3 task sets {sorted(sets)} at {results.get('sim_spp')} spp, overheads "
          f"{1000 * o['dispatch_s']:.0f} + {1000 * o['report_s']:.0f} ms per task (SIMULATED)")
    print(f"{'agents':>6} {'tasks':>5} {'makespan':>9} {'/ideal':>7} {'hetero':>8} {'/ideal':>7} {'fail':>8}")
    for n in (1, 2, 4, 8, 16, 32, 64):
        count = min((k for k in sets if k >= 4 * n), default=max(sets))
        tasks = sets[count]
        homo = simulate(tasks, [SimAgent(name=f"a{i}") for i in range(n)], overheads=overheads)
        speeds = [args.speed_spread ** (i / (n - 1)) if n > 1 else 1.0 for i in range(n)]
        hetero = simulate(tasks, [SimAgent(name=f"a{i}", speed=s) for i, s in enumerate(speeds)],
                          overheads=overheads)
        fail = "-"
        if n > 1:
            crew = [SimAgent(name=f"a{i}", fails_at=0.5 * homo.makespan if i < max(1, n // 4) else None)
                    for i in range(n)]
            fail = f"{simulate(tasks, crew, overheads=Overheads(dispatch_s=o['dispatch_s'], report_s=o['report_s'], detect_s=args.detect)).makespan:8.3f}"
        print(f"{n:>6} {len(tasks):>5} {homo.makespan:>9.3f} {homo.ratio:>7.3f} {hetero.makespan:>8.3f} "
              f"{hetero.ratio:>7.3f} {fail:>8}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
