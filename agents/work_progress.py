"""The Master's bookkeeping of one work: which task is open, with whom, or done (no I/O).

All the state the Master's auction loop needs, and nothing about how messages travel. Each task
is in one of three states:

    open --award--> assigned(agent) --finish--> done
                        +-- fail / time out / vanish --> open (or the work fails)

A task finished by an agent it is no longer assigned to (a late result after a timeout, a
duplicate) is refused, so no tile is ever counted twice. Credits (`magarro.agents.credits`)
and the failure history (`magarro.agents.auction`) are updated here as outcomes arrive; the
auction rounds read them through `auction_inputs`.

One source of truth: this is the model of a work's tasks, and the Blackboard is its journal
(write-through). Each transition that changes a task returns the Blackboard write that records
it (`award` -> `bb-assign`, `finish` -> `bb-write-real` with the tile, `give_back` ->
`bb-release`), which the Master sends at once; a restarted Master rebuilds the model from the
journal (`restore`: finished tiles reused, assignments of the Master that stopped released).
T_real comes one way: in the agent's tile result, journalled by the Master once it accepted the
tile (a tile whose pixels it refused is never recorded as done).
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from dataclasses import dataclass, field

from magarro.agents import auction, credits
from magarro.agents.auction import FailureHistory, WorkFailure
from magarro.agents.credits import CreditLedger, TaskOutcome
from magarro.ontology.blackboard import BbAssign, BbRelease, BbRow, BbWriteReal, TaskState
from magarro.ontology.rendering import OpenTask, TileResult

# How long an assigned task may take, relative to its estimate, before it counts as timed out
# (plus a fixed slack for fetching the scene, compiling kernels and storing the tile).
TIMEOUT_FACTOR = 4.0
TIMEOUT_SLACK_S = 30.0


@dataclass(frozen=True, slots=True)
class Assignment:
    agent: str
    t_est: float | None
    since: float
    deadline: float


@dataclass(frozen=True, slots=True)
class Finished:
    agent: str
    result: object            # the tile-result term (or any record of the finished tile)
    t_est: float | None
    t_real: float
    reused: bool = False      # finished in an earlier run of the Master (Blackboard)


@dataclass
class WorkProgress:
    """One work's tasks (id -> complexity in [0, 1]) and what happened to them."""

    complexity: dict[str, float]
    ledger: CreditLedger = field(default_factory=CreditLedger)
    history: FailureHistory = field(default_factory=FailureHistory)
    costs: dict[str, float] = field(default_factory=dict)           # reference seconds
    assigned: dict[str, Assignment] = field(default_factory=dict)   # task -> assignment
    done: dict[str, Finished] = field(default_factory=dict)
    attempts: dict[str, int] = field(default_factory=dict)
    events: list[str] = field(default_factory=list)                 # for the report
    work_id: str = "work"                                           # its id in the journal

    # -- queries -----------------------------------------------------------------------------

    @property
    def open(self) -> list[str]:
        """Open tasks, most complex first (ties by id)."""
        ids = [t for t in self.complexity if t not in self.assigned and t not in self.done]
        return sorted(ids, key=lambda t: (-self.complexity[t], t))

    @property
    def finished(self) -> bool:
        return len(self.done) == len(self.complexity)

    def busy_agents(self) -> set[str]:
        return {a.agent for a in self.assigned.values()}

    def task_of(self, agent: str) -> str | None:
        return next((t for t, a in self.assigned.items() if a.agent == agent), None)

    def failure(self) -> WorkFailure | None:
        """The verdict that gives the work up: one task failed by three different agents."""
        return auction.work_failure(self.history)

    def auction_inputs(self) -> list[OpenTask]:
        """The open tasks as the cfp carries them (with the profiled cost, when known)."""
        return [OpenTask(task_id=t, complexity=self.complexity[t], t_est=self.costs.get(t))
                for t in self.open]

    def overdue(self, now: float | None = None) -> list[str]:
        now = time.time() if now is None else now
        return sorted(t for t, a in self.assigned.items() if a.deadline < now)

    # -- transitions ---------------------------------------------------------------------------

    def restore(self, rows: Iterable[BbRow]) -> list[BbRelease]:
        """The model rebuilt from the journal's rows (a restarted Master): done tasks with their
        tile are reused; the releases to journal for tasks left assigned by the Master that
        stopped (their agents were never told to go on)."""
        releases = []
        for row in rows:
            if row.state is TaskState.DONE and row.result is not None:
                self.reuse(row.id_task, row.agent or "?", row.result, row.t_est,
                           row.t_real or row.result.t_real)
            elif row.state is TaskState.ASSIGNED:
                releases.append(BbRelease(id_work=self.work_id, id_task=row.id_task,
                                          reason="the Master restarted"))
        return releases

    def reuse(self, task_id: str, agent: str, result: object, t_est: float | None,
              t_real: float) -> None:
        """A task the Blackboard says was finished by an earlier run: not rendered again."""
        self._known(task_id)
        self.done[task_id] = Finished(agent, result, t_est, t_real, reused=True)
        self.events.append(f"{task_id}: reused from the Blackboard (done by {agent})")

    def award(self, task_id: str, agent: str, t_est: float | None,
              now: float | None = None) -> BbAssign:
        """Awards the task (ValueError unless it is open and the agent free); its journal entry.
        Taken here before the journal is written, so that a concurrent round cannot award it
        meanwhile; `withdraw` undoes it if the journal refuses."""
        self._known(task_id)
        if task_id not in self.open:
            raise ValueError(f"task {task_id} is not open")
        if agent in self.busy_agents():
            raise ValueError(f"{agent} already renders task {self.task_of(agent)}")
        now = time.time() if now is None else now
        budget = TIMEOUT_FACTOR * (t_est or self.costs.get(task_id) or 1.0) + TIMEOUT_SLACK_S
        self.assigned[task_id] = Assignment(agent, t_est, now, now + budget)
        self.attempts[task_id] = self.attempts.get(task_id, 0) + 1
        return BbAssign(id_work=self.work_id, id_task=task_id, agent=agent)

    def withdraw(self, task_id: str, agent: str) -> None:
        """Undo an award the journal refused (it never reached the agent): no penalty."""
        assignment = self.assigned.get(task_id)
        if assignment is not None and assignment.agent == agent:
            del self.assigned[task_id]
            self.attempts[task_id] -= 1

    def finish(self, task_id: str, agent: str, result: object, t_real: float,
               t_est: float | None = None) -> BbWriteReal | None:
        """The agent's accepted result for the task, and its journal entry (T_real and the
        tile, written by the Master for the agent); None (and nothing changes) unless the task
        is assigned to that agent right now. `t_est`: the agent's estimate for what it actually
        rendered (its rules may have cut samples), credited against `t_real` instead of the
        bid's estimate at the baseline settings."""
        assignment = self.assigned.get(task_id)
        if assignment is None or assignment.agent != agent:
            self.events.append(f"{task_id}: result from {agent} ignored (not assigned to it)")
            return None
        del self.assigned[task_id]
        t_est = t_est or assignment.t_est or t_real
        self.done[task_id] = Finished(agent, result, t_est, t_real)
        self.ledger = credits.apply(self.ledger, TaskOutcome.finished(agent, t_est=t_est,
                                                                      t_real=t_real))
        return BbWriteReal(id_work=self.work_id, id_task=task_id, t_real=t_real, agent=agent,
                           result=result if isinstance(result, TileResult) else None)

    def give_back(self, task_id: str, agent: str, outcome: credits.TaskEnd,
                  reason: str) -> BbRelease | None:
        """The agent failed, timed out or vanished: the task is open again (for others), or
        failed when this gives the work up (`failure()`); the journal entry, None (nothing
        changes) unless the task is assigned to that agent."""
        assignment = self.assigned.get(task_id)
        if assignment is None or assignment.agent != agent:
            return None
        del self.assigned[task_id]
        self.ledger = credits.apply(self.ledger, TaskOutcome(agent=agent, outcome=outcome))
        self.history = auction.record_failure(self.history, task_id, agent,
                                              f"{outcome.value}: {reason}")
        self.events.append(f"{task_id}: {outcome.value} on {agent} ({reason}); re-auctioned")
        return BbRelease(id_work=self.work_id, id_task=task_id, reason=reason[:4000],
                         give_up=self.failure() is not None)

    def _known(self, task_id: str) -> None:
        if task_id not in self.complexity:
            raise KeyError(f"task {task_id} is not part of this work")
