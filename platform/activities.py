"""An agent's own activities, beside its conversations: a coroutine run once, or every N seconds.

The SPADE side of them: each is a SPADE behaviour of the agent (so it ends with the agent), and
`agents/` never imports SPADE (a test holds that). An activity gets no messages (it has no
template: `FipaAgent.dispatch` routes messages only to conversations and responders), and an
activity that raises is logged with its traceback; a periodic one runs again at its next period.

    run_once(agent, agent.join_platform)
    sweep = run_every(agent, 300.0, agent.collect, first_after=300.0)
    sweep.kill()
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable
from datetime import datetime, timedelta

from spade.behaviour import OneShotBehaviour, PeriodicBehaviour

Work = Callable[[], Awaitable[object]]


async def _run_logged(behaviour, work: Work) -> None:
    try:
        await work()
    except Exception:  # noqa: BLE001 (one failed run must not end the agent or the next run)
        behaviour.agent.log.exception("activity %s failed", getattr(work, "__name__", work))


class _Once(OneShotBehaviour):
    def __init__(self, work: Work) -> None:
        super().__init__()
        self.work = work

    async def run(self) -> None:
        await _run_logged(self, self.work)


class _Every(PeriodicBehaviour):
    def __init__(self, work: Work, period: float, start_at: datetime | None) -> None:
        super().__init__(period=period, start_at=start_at)
        self.work = work

    async def run(self) -> None:
        await _run_logged(self, self.work)


class Activity:
    """A running activity; `kill()` ends it (a run in progress finishes)."""

    def __init__(self, behaviour) -> None:
        self._behaviour = behaviour

    def kill(self) -> None:
        self._behaviour.kill()

    @property
    def done(self) -> bool:
        return self._behaviour.is_killed() or self._behaviour.is_done()


def run_once(agent, work: Work) -> Activity:
    """Runs `await work()` once, soon (the agent's `setup` may add it before it starts)."""
    behaviour = _Once(work)
    agent.add_behaviour(behaviour)
    return Activity(behaviour)


def run_every(agent, period: float, work: Work, *, first_after: float = 0.0) -> Activity:
    """Runs `await work()` every `period` seconds, the first time `first_after` seconds from
    now."""
    if not period > 0:
        raise ValueError(f"period {period}: an activity repeats after a positive period")
    # SPADE compares naive local times.
    start_at = datetime.now() + timedelta(seconds=first_after) if first_after > 0 else None
    behaviour = _Every(work, period, start_at)
    agent.add_behaviour(behaviour)
    return Activity(behaviour)
