"""The farm's memory of render agents that fail: cut off from a work, isolated from the farm.

Rules (constants below), over failed and timed-out tasks (an agent whose process vanished is not
blamed here: the DF drops it, and it is welcome back once it joins again):

- an agent that fails `WORK_FAILURE_LIMIT` (3) tasks of one work is cut off from that work: it
  is not offered that work's tasks again (the work goes on with the others);
- an agent cut off from `ISOLATE_AFTER_WORKS` (2) different works within `ISOLATE_WINDOW_S`
  (an hour) fails repeatedly, not by a bad scene: the farm isolates it for `ISOLATION_S` (30
  minutes), offering it no task of any work; isolation ends by itself, and a further cut-off
  within the window isolates it again at once.

`FailureState` and `record_failure` are pure (times are Unix seconds, since the record outlives
the process); `FailureRecord` keeps the state in a JSON file in the farm's state folder, written
atomically after each change, so that a restarted `magarro serve` still isolates the agent.
Entries older than `FORGET_AFTER_S` are dropped when the record changes.
"""

from __future__ import annotations

import json
import os
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import MappingProxyType
from typing import Mapping

WORK_FAILURE_LIMIT = 3
ISOLATE_AFTER_WORKS = 2
ISOLATE_WINDOW_S = 3600.0
ISOLATION_S = 1800.0
FORGET_AFTER_S = 24 * 3600.0
FILE_NAME = "agent-failures.json"


@dataclass(frozen=True, slots=True)
class WorkFailures:
    count: int
    last_at: float
    cut_at: float | None = None     # when the count reached the limit


@dataclass(frozen=True, slots=True)
class AgentFailures:
    works: Mapping[str, WorkFailures] = field(default_factory=lambda: MappingProxyType({}))
    isolated_until: float = 0.0

    def cut_offs(self, since: float) -> list[str]:
        return [w for w, f in self.works.items() if f.cut_at is not None and f.cut_at >= since]


@dataclass(frozen=True, slots=True)
class FailureState:
    """Agent name (bare JID) -> its failures by work and its isolation."""

    agents: Mapping[str, AgentFailures] = field(default_factory=lambda: MappingProxyType({}))

    def cut_off(self, work_id: str) -> frozenset[str]:
        """Agents not to be offered this work's tasks again."""
        return frozenset(a for a, r in self.agents.items()
                         if (f := r.works.get(work_id)) is not None and f.cut_at is not None)

    def isolated(self, now: float) -> dict[str, float]:
        """Isolated agents -> the Unix time their isolation ends."""
        return {a: r.isolated_until for a, r in self.agents.items() if r.isolated_until > now}

    def failures(self, agent: str) -> int:
        return sum(f.count for f in self.agents.get(agent, AgentFailures()).works.values())


def record_failure(state: FailureState, agent: str, work_id: str,
                   now: float) -> tuple[FailureState, str | None]:
    """The state after `agent` failed a task of `work_id` at `now`, and what it decided (a line
    for the work's events and the log), or None when it decided nothing new."""
    if not agent or not work_id:
        raise ValueError("a failure needs the agent's name and the work id")
    record = state.agents.get(agent, AgentFailures())
    works = {w: f for w, f in record.works.items() if now - f.last_at <= FORGET_AFTER_S}
    before = works.get(work_id, WorkFailures(0, now))
    count = before.count + 1
    cut_at = before.cut_at
    decided = None
    if cut_at is None and count >= WORK_FAILURE_LIMIT:
        cut_at = now
        decided = f"{agent} failed {count} tasks of work {work_id}: not offered its tasks again"
    works[work_id] = WorkFailures(count, now, cut_at)
    record = replace(record, works=MappingProxyType(works))
    if decided is not None:
        recent = record.cut_offs(now - ISOLATE_WINDOW_S)
        if len(recent) >= ISOLATE_AFTER_WORKS:
            record = replace(record, isolated_until=now + ISOLATION_S)
            decided = (f"{agent} was cut off from {len(recent)} works within "
                       f"{ISOLATE_WINDOW_S / 60:.0f} min ({', '.join(sorted(recent))}): "
                       f"isolated from the farm for {ISOLATION_S / 60:.0f} min")
    agents = {a: r for a, r in state.agents.items() if a != agent and _remembered(r, now)}
    agents[agent] = record
    return FailureState(MappingProxyType(agents)), decided


def _remembered(record: AgentFailures, now: float) -> bool:
    return record.isolated_until > now or any(now - f.last_at <= FORGET_AFTER_S
                                              for f in record.works.values())


class FailureRecord:
    """The farm's `FailureState`, kept in `folder/agent-failures.json`. `task_failed` changes
    the state at once; `save` (a file write: the Master runs it in a worker thread) writes the
    state as it is then, one writer at a time."""

    def __init__(self, folder: Path) -> None:
        self.path = Path(folder) / FILE_NAME
        self.state = _load(self.path)
        self._writing = threading.Lock()

    def task_failed(self, agent: str, work_id: str, now: float | None = None) -> str | None:
        self.state, decided = record_failure(self.state, agent, work_id,
                                             time.time() if now is None else now)
        return decided

    def cut_off(self, work_id: str) -> frozenset[str]:
        return self.state.cut_off(work_id)

    def isolated(self, now: float | None = None) -> dict[str, float]:
        return self.state.isolated(time.time() if now is None else now)

    def save(self) -> None:
        state = self.state
        data = {a: {"isolated-until": r.isolated_until,
                    "works": {w: {"count": f.count, "last-at": f.last_at, "cut-at": f.cut_at}
                              for w, f in r.works.items()}}
                for a, r in state.agents.items()}
        with self._writing:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            scratch = self.path.with_suffix(".tmp")
            scratch.write_text(json.dumps(data, indent=1, sort_keys=True))
            os.replace(scratch, self.path)


def _load(path: Path) -> FailureState:
    """The saved state; an unreadable file is named, not silently forgotten."""
    if not path.exists():
        return FailureState()
    try:
        data = json.loads(path.read_text())
        agents = {agent: AgentFailures(
            works=MappingProxyType({w: WorkFailures(int(f["count"]), float(f["last-at"]),
                                                    None if f["cut-at"] is None
                                                    else float(f["cut-at"]))
                                    for w, f in record["works"].items()}),
            isolated_until=float(record["isolated-until"]))
            for agent, record in data.items()}
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as error:
        raise ValueError(f"{path}: not a failure record ({type(error).__name__}: {error}); "
                         "move it aside to start afresh") from None
    return FailureState(MappingProxyType(agents))
