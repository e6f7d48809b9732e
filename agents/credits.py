"""The Master's credit ledger: each render agent's record of successes and failures (paper,
"Auctioning": "the credit of an agent represents the success and failure w.r.t. previous tasks").

Pure functions over immutable values: `apply(ledger, outcome) -> ledger`. The Master keeps one
ledger, applies each task's outcome, and the auction reads credits to resolve conflicting bids.

Rules (constants below):

- A finished task earns up to `REWARD` credits, scaled by how well the agent's estimate held:
  `REWARD * accuracy` with `accuracy = min(T_est / T_real, T_real / T_est)`, 1 for an exact
  estimate, 0.5 for one 2x off either way, 0.01 for 100x. Finishing always earns something
  (the tile is there), and reliable estimates earn most, since the Master plans with them.
- A failure (the agent reports `failure`) costs `FAILURE_PENALTY`; a timeout (silence past
  reply-by) or vanishing (presence lost mid-task) costs `TIMEOUT_PENALTY`, more, because the
  Master waited for it before it could re-auction the task.
- Credits stay within [`CREDIT_MIN`, `CREDIT_MAX`], so a long good record cannot shield an agent
  that has started to fail, and a bad one is not a debt for ever.
- An agent loses its bids (`may_bid` is False) once it has failed `MAX_CONSECUTIVE_FAILURES`
  tasks in a row, or its credit is at or below `BID_THRESHOLD`. Since an agent that may not bid
  wins no task, it cannot earn its way back within this ledger: exclusion lasts as long as the
  Master's ledger (one Master run). A new agent name starts afresh at `INITIAL_CREDIT`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import StrEnum
from types import MappingProxyType
from typing import Mapping

INITIAL_CREDIT = 0.0
REWARD = 1.0
FAILURE_PENALTY = 2.0
TIMEOUT_PENALTY = 3.0
CREDIT_MIN = -10.0
CREDIT_MAX = 10.0
BID_THRESHOLD = -6.0
MAX_CONSECUTIVE_FAILURES = 3


class CreditError(ValueError):
    """An outcome the ledger cannot record."""


class TaskEnd(StrEnum):
    """How an awarded task ended (one `TaskOutcome` records it for the ledger)."""

    FINISHED = "finished"
    FAILED = "failed"
    TIMED_OUT = "timed-out"
    VANISHED = "vanished"


@dataclass(frozen=True, kw_only=True, slots=True)
class TaskOutcome:
    """What happened to one task awarded to `agent`. Times only for FINISHED."""

    agent: str
    outcome: TaskEnd
    t_est: float | None = None
    t_real: float | None = None

    def __post_init__(self) -> None:
        if not self.agent:
            raise CreditError("an outcome needs the agent's name")
        object.__setattr__(self, "outcome", TaskEnd(self.outcome))
        if self.outcome is TaskEnd.FINISHED:
            for name in ("t_est", "t_real"):
                value = getattr(self, name)
                if value is None or isinstance(value, bool) or not isinstance(
                        value, (int, float)) or not math.isfinite(value) or value <= 0:
                    raise CreditError(f"a finished task needs a positive finite {name}, "
                                      f"got {value!r}")

    @staticmethod
    def finished(agent: str, *, t_est: float, t_real: float) -> TaskOutcome:
        return TaskOutcome(agent=agent, outcome=TaskEnd.FINISHED, t_est=t_est, t_real=t_real)

    @staticmethod
    def failed(agent: str) -> TaskOutcome:
        return TaskOutcome(agent=agent, outcome=TaskEnd.FAILED)

    @staticmethod
    def timed_out(agent: str) -> TaskOutcome:
        return TaskOutcome(agent=agent, outcome=TaskEnd.TIMED_OUT)

    @staticmethod
    def vanished(agent: str) -> TaskOutcome:
        return TaskOutcome(agent=agent, outcome=TaskEnd.VANISHED)


@dataclass(frozen=True, kw_only=True, slots=True)
class AgentRecord:
    credit: float = INITIAL_CREDIT
    finished: int = 0
    failed: int = 0
    timed_out: int = 0
    consecutive_failures: int = 0

    @property
    def may_bid(self) -> bool:
        return (self.consecutive_failures < MAX_CONSECUTIVE_FAILURES
                and self.credit > BID_THRESHOLD)


_EMPTY = AgentRecord()


@dataclass(frozen=True, slots=True)
class CreditLedger:
    """Agent name -> record; agents never seen have the initial record."""

    records: Mapping[str, AgentRecord] = field(default_factory=lambda: MappingProxyType({}))

    def record(self, agent: str) -> AgentRecord:
        return self.records.get(agent, _EMPTY)

    def credit(self, agent: str) -> float:
        return self.record(agent).credit

    def may_bid(self, agent: str) -> bool:
        return self.record(agent).may_bid


def accuracy(t_est: float, t_real: float) -> float:
    """1 for an exact estimate, 1/r for one r times off either way."""
    return min(t_est / t_real, t_real / t_est)


def reward(t_est: float, t_real: float) -> float:
    return REWARD * accuracy(t_est, t_real)


def apply(ledger: CreditLedger, outcome: TaskOutcome) -> CreditLedger:
    """The ledger after `outcome`."""
    old = ledger.record(outcome.agent)
    if outcome.outcome is TaskEnd.FINISHED:
        new = replace(old, credit=old.credit + reward(outcome.t_est, outcome.t_real),
                      finished=old.finished + 1, consecutive_failures=0)
    elif outcome.outcome is TaskEnd.FAILED:
        new = replace(old, credit=old.credit - FAILURE_PENALTY, failed=old.failed + 1,
                      consecutive_failures=old.consecutive_failures + 1)
    else:  # timed out or vanished: the Master waited for nothing
        new = replace(old, credit=old.credit - TIMEOUT_PENALTY, timed_out=old.timed_out + 1,
                      consecutive_failures=old.consecutive_failures + 1)
    new = replace(new, credit=min(CREDIT_MAX, max(CREDIT_MIN, new.credit)))
    return CreditLedger(MappingProxyType({**ledger.records, outcome.agent: new}))


def apply_all(ledger: CreditLedger, outcomes) -> CreditLedger:
    for outcome in outcomes:
        ledger = apply(ledger, outcome)
    return ledger
