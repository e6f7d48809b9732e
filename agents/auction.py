"""Auction resolution inside the Master (paper, "Auctioning"), as pure functions.

One round: the Master sends a CFP with the open tasks to the idle render agents; each agent
proposes for the most complex open tasks it can take (a `Proposal` naming one or more task ids).
`resolve` then assigns each task to at most one agent:

1. tasks are taken from the most complex down (complexity descending, then task id), since the
   paper's agents "try to obtain more complex tasks first" and the slowest task bounds the work;
2. for each task the candidates are the agents that proposed for it, may bid by their credits
   (`magarro.agents.credits`), have not failed this task before, and have capacity left
   (an idle agent takes one task at a time unless it says otherwise);
3. the winner is the candidate with most credit; ties go to the lower time estimate it gave
   (none counts as slowest), then to the smaller agent name, so the result never depends on the
   order proposals arrived in.

Every proposer that wins nothing is rejected with a reason. Tasks nobody could take are listed
(`unassigned`) with no verdict: the Master keeps them open for the next round.

`FailureHistory` records who failed which task, so a re-auctioned task excludes them, and
`work_failure` gives the verdict: a work fails only once `MAX_DISTINCT_FAILURES` (3) different
agents failed one task, with an error naming the task, the agents and their reasons.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum
from types import MappingProxyType
from typing import Iterable, Mapping

from magarro.agents.credits import CreditLedger

MAX_DISTINCT_FAILURES = 3


class AuctionError(ValueError):
    """Input that an auction round cannot be resolved from."""


@dataclass(frozen=True, kw_only=True, slots=True)
class OpenTask:
    task_id: str
    complexity: float

    def __post_init__(self) -> None:
        if not self.task_id:
            raise AuctionError("an open task needs an id")
        if not _finite(self.complexity) or self.complexity < 0:
            raise AuctionError(f"task {self.task_id}: complexity must be a finite number >= 0, "
                               f"got {self.complexity!r}")


@dataclass(frozen=True, kw_only=True, slots=True)
class Proposal:
    """One agent's bid: the tasks it would take, with its time estimate for each (seconds)."""

    agent: str
    task_ids: tuple[str, ...]
    t_est: Mapping[str, float] = field(default_factory=lambda: MappingProxyType({}))
    capacity: int = 1

    def __post_init__(self) -> None:
        if not self.agent:
            raise AuctionError("a proposal needs the agent's name")
        if isinstance(self.task_ids, str):
            raise AuctionError(f"{self.agent}: task_ids must be a sequence of ids, not a string")
        object.__setattr__(self, "task_ids", tuple(self.task_ids))
        object.__setattr__(self, "t_est", MappingProxyType(dict(self.t_est)))
        if isinstance(self.capacity, bool) or not isinstance(self.capacity, int) \
                or self.capacity < 1:
            raise AuctionError(f"{self.agent}: capacity must be an integer >= 1, "
                               f"got {self.capacity!r}")
        for task_id, seconds in self.t_est.items():
            if not _finite(seconds) or seconds <= 0:
                raise AuctionError(f"{self.agent}: estimate for {task_id} must be a positive "
                                   f"finite number of seconds, got {seconds!r}")


class RejectReason(StrEnum):
    OUTBID = "outbid"                  # every task it bid for went to an agent with more credit
    EXCLUDED = "excluded"              # too many failures: it may not bid (credits)
    FAILED_BEFORE = "failed-before"    # it bid only for tasks it has failed already
    NO_OPEN_TASK = "no-open-task"      # it bid only for tasks that are not open


@dataclass(frozen=True, kw_only=True, slots=True)
class Award:
    task_id: str
    agent: str


@dataclass(frozen=True, kw_only=True, slots=True)
class Rejection:
    agent: str
    reason: RejectReason


@dataclass(frozen=True, kw_only=True, slots=True)
class AuctionResult:
    awards: tuple[Award, ...]          # most complex task first
    rejections: tuple[Rejection, ...]  # by agent name
    unassigned: tuple[str, ...]        # open tasks nobody could take this round

    def winner_of(self, task_id: str) -> str | None:
        return next((a.agent for a in self.awards if a.task_id == task_id), None)


@dataclass(frozen=True, kw_only=True, slots=True)
class Failure:
    agent: str
    reason: str


@dataclass(frozen=True, slots=True)
class FailureHistory:
    """Task id -> the failures of that task, in the order they happened."""

    by_task: Mapping[str, tuple[Failure, ...]] = field(
        default_factory=lambda: MappingProxyType({}))

    def failed_by(self, task_id: str) -> frozenset[str]:
        return frozenset(f.agent for f in self.by_task.get(task_id, ()))


@dataclass(frozen=True, kw_only=True, slots=True)
class WorkFailure:
    task_id: str
    failures: tuple[Failure, ...]

    @property
    def message(self) -> str:
        who = "; ".join(f"{f.agent}: {f.reason}" for f in self.failures)
        return (f"task {self.task_id} failed on {len(self.failed_agents)} different agents "
                f"({who}); the work is given up")

    @property
    def failed_agents(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(f.agent for f in self.failures))


def record_failure(history: FailureHistory, task_id: str, agent: str,
                   reason: str) -> FailureHistory:
    if not task_id or not agent:
        raise AuctionError("a failure needs the task id and the agent's name")
    failures = history.by_task.get(task_id, ()) + (Failure(agent=agent, reason=reason or "?"),)
    return FailureHistory(MappingProxyType({**history.by_task, task_id: failures}))


def work_failure(history: FailureHistory) -> WorkFailure | None:
    """The verdict: the first task (by id) that `MAX_DISTINCT_FAILURES` agents failed, or None."""
    for task_id in sorted(history.by_task):
        if len(history.failed_by(task_id)) >= MAX_DISTINCT_FAILURES:
            return WorkFailure(task_id=task_id, failures=history.by_task[task_id])
    return None


def resolve(open_tasks: Iterable[OpenTask], proposals: Iterable[Proposal], ledger: CreditLedger,
            history: FailureHistory = FailureHistory()) -> AuctionResult:
    """One auction round: see the module docstring."""
    tasks = sorted(open_tasks, key=lambda t: (-t.complexity, t.task_id))
    ids = [t.task_id for t in tasks]
    if len(set(ids)) != len(ids):
        raise AuctionError(f"open tasks repeat an id: {sorted({i for i in ids if ids.count(i) > 1})}")
    proposals = list(proposals)
    agents = [p.agent for p in proposals]
    if len(set(agents)) != len(agents):
        raise AuctionError("one proposal per agent and round; repeated: "
                           f"{sorted({a for a in agents if agents.count(a) > 1})}")

    open_ids = set(ids)
    capacity = {p.agent: p.capacity for p in proposals if ledger.may_bid(p.agent)}
    bidders: dict[str, list[Proposal]] = {task_id: [] for task_id in ids}
    for proposal in proposals:
        if proposal.agent in capacity:
            for task_id in dict.fromkeys(proposal.task_ids):
                if task_id in open_ids and proposal.agent not in history.failed_by(task_id):
                    bidders[task_id].append(proposal)

    awards, unassigned, won = [], [], set()
    for task_id in ids:
        candidates = [p for p in bidders[task_id] if capacity[p.agent] > 0]
        if not candidates:
            unassigned.append(task_id)
            continue
        best = min(candidates, key=lambda p: (-ledger.credit(p.agent),
                                              p.t_est.get(task_id, math.inf), p.agent))
        capacity[best.agent] -= 1
        won.add(best.agent)
        awards.append(Award(task_id=task_id, agent=best.agent))

    rejections = []
    for proposal in sorted(proposals, key=lambda p: p.agent):
        if proposal.agent in won:
            continue
        rejections.append(Rejection(agent=proposal.agent, reason=_why_lost(
            proposal, ledger, history, open_ids)))
    return AuctionResult(awards=tuple(awards), rejections=tuple(rejections),
                         unassigned=tuple(unassigned))


def _why_lost(proposal: Proposal, ledger: CreditLedger, history: FailureHistory,
              open_ids: set[str]) -> RejectReason:
    if not ledger.may_bid(proposal.agent):
        return RejectReason.EXCLUDED
    wanted = [t for t in proposal.task_ids if t in open_ids]
    if not wanted:
        return RejectReason.NO_OPEN_TASK
    if all(proposal.agent in history.failed_by(t) for t in wanted):
        return RejectReason.FAILED_BEFORE
    return RejectReason.OUTBID


def _finite(value: object) -> bool:
    return not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)
