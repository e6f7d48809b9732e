"""The Master's queue policy: which work's frames start, which work's tasks go to auction, and
which control action a work's state allows. Pure functions, no I/O, no SPADE.

A work is queued, running, paused, cancelled, done or failed. A work of N frames is N runs of
the Master's auction path (one per frame); `MAX_ACTIVE_RUNS` frames of all works render at once,
highest priority first (ties: earlier submission, then frame order). Free agents are shared
among the active runs in the same order, each run taking at most as many agents as it has open
tasks, so a high-priority work takes every agent it can use and lower ones get the rest.

Why two active runs: a render agent keeps the last two scenes loaded; a third run would make
agents load scenes again between tasks. A paused run keeps its tiles but gives up its slot.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from magarro.ontology.farm import Action, WorkState

MAX_ACTIVE_RUNS = 2

S, A = WorkState, Action

# (state, action) -> the state it leads to. Anything missing is refused with `refusal`.
TRANSITIONS: dict[tuple[WorkState, Action], WorkState] = {
    (S.QUEUED, A.CANCEL): S.CANCELLED,
    (S.RUNNING, A.CANCEL): S.CANCELLED,
    (S.PAUSED, A.CANCEL): S.CANCELLED,
    (S.QUEUED, A.PAUSE): S.PAUSED,
    (S.RUNNING, A.PAUSE): S.PAUSED,
    (S.PAUSED, A.RESUME): S.QUEUED,     # the scheduler makes it running again at once if it ran
    (S.FAILED, A.RETRY): S.QUEUED,
    (S.CANCELLED, A.RETRY): S.QUEUED,
    (S.DONE, A.RETRY): S.QUEUED,
}

FINAL = frozenset({S.CANCELLED, S.DONE, S.FAILED})


def control(state: WorkState, action: Action) -> WorkState:
    """The state `action` leads to from `state`; ValueError with the reason if not allowed."""
    target = TRANSITIONS.get((state, action))
    if target is None:
        allowed = sorted(a.value for s, a in TRANSITIONS if s is state)
        raise ValueError(f"cannot {action.value} a work that is {state.value} (allowed: "
                         f"{', '.join(allowed) or 'nothing'})")
    return target


@dataclass(frozen=True, slots=True)
class Candidate:
    """A frame that could render: its work's priority and submission order."""

    work_id: str
    frame_index: int
    priority: int
    order: int
    state: WorkState


def _rank(priority: int, order: int, index: int = 0) -> tuple:
    return (-priority, order, index)


def frames_to_start(waiting: Iterable[Candidate], active: int,
                    limit: int = MAX_ACTIVE_RUNS) -> list[Candidate]:
    """The waiting frames to start now (best first) so that at most `limit` run at once.
    Frames of paused and finished works never start."""
    free = max(0, limit - active)
    ready = [c for c in waiting if c.state in (S.QUEUED, S.RUNNING)]
    return sorted(ready, key=lambda c: _rank(c.priority, c.order, c.frame_index))[:free]


@dataclass(frozen=True, slots=True)
class Demand:
    """An active run asking for agents: its open tasks and who may render them."""

    run_id: str
    priority: int
    order: int
    frame_index: int
    open_tasks: int
    paused: bool = False
    eligible: frozenset[str] | None = None   # None: every agent


def share_agents(demands: Sequence[Demand], free: Iterable[str]) -> dict[str, list[str]]:
    """Free agents for each run's next auction round: runs in priority order, each takes up to
    its open tasks of the agents still unclaimed (and eligible for it); paused runs take none.
    Agents are handed out in sorted order, so the outcome does not depend on set order."""
    left = sorted(set(free))
    shares: dict[str, list[str]] = {}
    for demand in sorted(demands, key=lambda d: _rank(d.priority, d.order, d.frame_index)):
        if demand.paused or demand.open_tasks <= 0:
            continue
        mine = [a for a in left if demand.eligible is None or a in demand.eligible]
        mine = mine[: demand.open_tasks]
        if mine:
            shares[demand.run_id] = mine
            left = [a for a in left if a not in mine]
    return shares


def work_state_of(frames: Sequence[str], requested: WorkState) -> WorkState:
    """A work's state from its frames' states ("waiting", "running", "done", "failed",
    "cancelled") once none is left to run: done when all are done, failed when any failed;
    otherwise the state the queue holds (`requested`)."""
    if requested in (S.CANCELLED, S.PAUSED):
        return requested
    if frames and all(f == "done" for f in frames):
        return S.DONE
    if any(f in ("waiting", "running") for f in frames):
        return requested
    return S.FAILED if any(f == "failed" for f in frames) else requested
