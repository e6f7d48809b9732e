"""Auction resolution inside the Master (paper, "Auctioning"), as pure functions.

One round: the Master sends a CFP with the open tasks (`open-task` terms) to the idle render
agents; each agent proposes for the most complex open tasks it can take (a `bid` naming one or
more task ids, the same term the agent sent). `resolve` then assigns each task to at most one
agent:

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
from magarro.ontology.rendering import Bid, OpenTask

MAX_DISTINCT_FAILURES = 3


class AuctionError(ValueError):
    """Input that an auction round cannot be resolved from."""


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


def resolve(open_tasks: Iterable[OpenTask], bids: Mapping[str, Bid], ledger: CreditLedger,
            history: FailureHistory = FailureHistory()) -> AuctionResult:
    """One auction round: see the module docstring. `bids`: each bidder's name -> its bid (the
    bidder is the propose's sender, so one bid per agent and round)."""
    tasks = sorted(open_tasks, key=lambda t: (-t.complexity, t.task_id))
    for task in tasks:
        _check_task(task)
    ids = [t.task_id for t in tasks]
    if len(set(ids)) != len(ids):
        raise AuctionError(f"open tasks repeat an id: {sorted({i for i in ids if ids.count(i) > 1})}")
    for agent, bid in bids.items():
        _check_bid(agent, bid)

    open_ids = set(ids)
    capacity = {agent: bid.capacity for agent, bid in bids.items() if ledger.may_bid(agent)}
    bidders: dict[str, list[str]] = {task_id: [] for task_id in ids}
    for agent in capacity:
        for task_id in dict.fromkeys(c.task_id for c in bids[agent].choices):
            if task_id in open_ids and agent not in history.failed_by(task_id):
                bidders[task_id].append(agent)

    awards, unassigned, won = [], [], set()
    for task_id in ids:
        candidates = [a for a in bidders[task_id] if capacity[a] > 0]
        if not candidates:
            unassigned.append(task_id)
            continue
        best = min(candidates, key=lambda a: (-ledger.credit(a),
                                              _estimate(bids[a], task_id), a))
        capacity[best] -= 1
        won.add(best)
        awards.append(Award(task_id=task_id, agent=best))

    rejections = [Rejection(agent=agent, reason=_why_lost(agent, bids[agent], ledger, history,
                                                          open_ids))
                  for agent in sorted(bids) if agent not in won]
    return AuctionResult(awards=tuple(awards), rejections=tuple(rejections),
                         unassigned=tuple(unassigned))


def _estimate(bid: Bid, task_id: str) -> float:
    """The bid's estimate for the task; none counts as slowest."""
    seconds = bid.estimate(task_id)
    return math.inf if seconds is None else seconds


def _why_lost(agent: str, bid: Bid, ledger: CreditLedger, history: FailureHistory,
              open_ids: set[str]) -> RejectReason:
    if not ledger.may_bid(agent):
        return RejectReason.EXCLUDED
    wanted = [c.task_id for c in bid.choices if c.task_id in open_ids]
    if not wanted:
        return RejectReason.NO_OPEN_TASK
    if all(agent in history.failed_by(t) for t in wanted):
        return RejectReason.FAILED_BEFORE
    return RejectReason.OUTBID


def _check_task(task: OpenTask) -> None:
    """The ontology checks ranges when it decodes; a term built in Python is checked here."""
    if not task.task_id:
        raise AuctionError("an open task needs an id")
    if not _finite(task.complexity) or task.complexity < 0:
        raise AuctionError(f"task {task.task_id}: complexity must be a finite number >= 0, "
                           f"got {task.complexity!r}")


def _check_bid(agent: str, bid: Bid) -> None:
    if not agent:
        raise AuctionError("a bid needs the agent's name")
    if isinstance(bid.capacity, bool) or not isinstance(bid.capacity, int) or bid.capacity < 1:
        raise AuctionError(f"{agent}: capacity must be an integer >= 1, got {bid.capacity!r}")
    for choice in bid.choices:
        if choice.t_est is not None and (not _finite(choice.t_est) or choice.t_est <= 0):
            raise AuctionError(f"{agent}: estimate for {choice.task_id} must be a positive "
                               f"finite number of seconds, got {choice.t_est!r}")


def _finite(value: object) -> bool:
    return not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)
