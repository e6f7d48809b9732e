"""When the Master's auction loop of a run must wake: on an event, or at its next deadline.

The loop (`MasterAgent._auction_until_done`) sleeps on `run.changed` and is woken by events: a
result or failure, a round that ended, a control (pause, resume, cancel), a Blackboard that
cannot write, and a change at the DF (`magarro.agents.render_directory`: an agent came, left or
changed what it advertises). All runs' events form one `WakeGroup`: the free agents of one run
are shared with the others (`work_queue.share_agents`), so a tile finished in one run may let
another call an agent.

What no message announces is a time: an assignment's deadline, the end of an agent's rest after
a refusal, the end of an isolation, a preview that is due, the patience with no agent at all.
`seconds_to_wake` is the time to the earliest of these (None: nothing is timed, sleep until an
event). No fixed tick: a run with nothing to do sends and computes nothing.
"""

from __future__ import annotations

import asyncio
import time
import weakref
from collections.abc import Iterable, Mapping

__all__ = ["WakeGroup", "seconds_to_wake"]

MIN_WAKE_S = 0.01   # a deadline just passed is handled now, without spinning on it


class WakeGroup:
    """Events that are set together: `event()` gives a member; setting any member sets all."""

    def __init__(self) -> None:
        self.members: weakref.WeakSet[_GroupEvent] = weakref.WeakSet()
        self.listeners: list = []   # called on every set (the queue's scheduler)

    def event(self) -> asyncio.Event:
        member = _GroupEvent(self)
        self.members.add(member)
        return member

    def set_all(self) -> None:
        for member in list(self.members):
            asyncio.Event.set(member)
        for listener in self.listeners:
            listener()


class _GroupEvent(asyncio.Event):
    def __init__(self, group: WakeGroup) -> None:
        super().__init__()
        self.group = group

    def set(self) -> None:
        self.group.set_all()


def seconds_to_wake(*, assignment_deadlines: Iterable[float] = (),
                    resting_until: Iterable[float] = (),
                    isolated_until: Mapping[str, float] | Iterable[float] = (),
                    preview_due: float | None = None, patience_until: float | None = None,
                    now_wall: float | None = None, now_mono: float | None = None
                    ) -> float | None:
    """Seconds until the earliest timed event, at least MIN_WAKE_S; None when nothing is timed.
    Wall-clock times (time.time): assignment deadlines, isolation ends; monotonic ones:
    rests, the preview, the patience."""
    now_wall = time.time() if now_wall is None else now_wall
    now_mono = time.monotonic() if now_mono is None else now_mono
    if isinstance(isolated_until, Mapping):
        isolated_until = isolated_until.values()
    waits = [t - now_wall for t in (*assignment_deadlines, *isolated_until)]
    waits += [t - now_mono for t in resting_until]
    waits += [t - now_mono for t in (preview_due, patience_until) if t is not None]
    return max(MIN_WAKE_S, min(waits)) if waits else None


def run_wake(run, *, isolated: Mapping[str, float], previews: bool,
             patience_until: float | None) -> float | None:
    """`seconds_to_wake` for one Master run (its assignments, rests and preview clock)."""
    now_mono = time.monotonic()
    clock = run.preview_clock
    preview = clock.last + clock.interval if previews and clock.pending else None
    return seconds_to_wake(
        assignment_deadlines=(a.deadline for a in run.progress.assigned.values()),
        resting_until=(t for t in run.resting.values() if t > now_mono),
        isolated_until=isolated, preview_due=preview,
        patience_until=patience_until if patience_until and patience_until > now_mono else None,
        now_mono=now_mono)
