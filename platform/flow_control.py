"""Per-sender flow control of an agent's incoming messages: pure, no SPADE, no I/O.

A flood from one sender (2000 requests at once) made every other agent wait behind it: a DF
search went from 0.01 s to 15 s (issue 11, 14). Each sender gets a token bucket: `burst`
messages at once, then `rate` per second. A message beyond that waits in the sender's own
backlog, which is released at the sender's rate, so other senders are served at once; a backlog
holds at most `backlog` messages, and what comes beyond is dropped (the agent answers
not-understood once per `notice_period`, never per message, so a flood does not get a flood
back). Nothing is reordered within one sender.

    flow = FlowControl(rate=100, burst=200, backlog=2000)
    match flow.admit(sender, now):      # "pass" | "wait" | "drop"
    flow.release(now) -> [(sender, message), ...]   # waiting messages whose turn came
    flow.next_release(now) -> seconds | None       # when to call release again

Senders are kept for the `senders` most recent ones (a bounded table). `FlowControl.from_env()`
reads `MAGARRO_FLOW_RATE` (messages per second per sender; 0 turns flow control off) and
`MAGARRO_FLOW_BURST`.
"""

from __future__ import annotations

import os
from collections import OrderedDict, deque
from dataclasses import dataclass, field
from typing import Any

RATE = 100.0         # messages per second per sender, sustained
BURST = 100          # at once; beyond, a sender is paced (never dropped below BACKLOG)
BACKLOG = 2000       # waiting messages per sender, beyond which they are dropped
NOTICE_PERIOD = 5.0  # at most one not-understood per sender per this many seconds
SENDERS = 4096


@dataclass
class _Sender:
    tokens: float
    stamp: float
    waiting: deque = field(default_factory=deque)
    noticed: float = float("-inf")
    dropped: int = 0


class FlowControl:
    def __init__(self, *, rate: float = RATE, burst: int = BURST, backlog: int = BACKLOG,
                 notice_period: float = NOTICE_PERIOD, senders: int = SENDERS) -> None:
        if rate <= 0 or burst < 1 or backlog < 0:
            raise ValueError("rate must be positive, burst at least 1, backlog not negative")
        self.rate, self.burst, self.backlog = float(rate), int(burst), int(backlog)
        self.notice_period = notice_period
        self.max_senders = senders
        self._senders: OrderedDict[str, _Sender] = OrderedDict()

    @classmethod
    def from_env(cls) -> FlowControl | None:
        rate = float(os.environ.get("MAGARRO_FLOW_RATE") or RATE)
        if rate <= 0:
            return None
        return cls(rate=rate, burst=int(os.environ.get("MAGARRO_FLOW_BURST") or BURST))

    def _sender(self, name: str, now: float) -> _Sender:
        state = self._senders.get(name)
        if state is None:
            state = self._senders[name] = _Sender(tokens=float(self.burst), stamp=now)
            while len(self._senders) > self.max_senders:
                oldest, old = next(iter(self._senders.items()))
                if old.waiting:  # never forget queued messages: keep it, stop trimming
                    break
                self._senders.pop(oldest)
        else:
            self._senders.move_to_end(name)
        state.tokens = min(self.burst, state.tokens + (now - state.stamp) * self.rate)
        state.stamp = now
        return state

    def admit(self, sender: str, now: float, message: Any = None) -> str:
        """"pass" (handle it now), "wait" (kept; `release` hands it back later) or "drop"."""
        state = self._sender(sender, now)
        if not state.waiting and state.tokens >= 1.0:
            state.tokens -= 1.0
            return "pass"
        if len(state.waiting) < self.backlog:
            state.waiting.append(message)
            return "wait"
        state.dropped += 1
        return "drop"

    def should_notice(self, sender: str, now: float) -> bool:
        """True at most once per `notice_period` per sender: time to tell it of the drops."""
        state = self._sender(sender, now)
        if now - state.noticed >= self.notice_period:
            state.noticed = now
            return True
        return False

    def release(self, now: float) -> list[tuple[str, Any]]:
        """Waiting messages whose turn has come, oldest first per sender."""
        out = []
        for name in [n for n, s in self._senders.items() if s.waiting]:
            state = self._sender(name, now)
            while state.waiting and state.tokens >= 1.0:
                state.tokens -= 1.0
                out.append((name, state.waiting.popleft()))
        return out

    def next_release(self, now: float) -> float | None:
        """Seconds until a waiting message may go (0 if one may now), None when none waits."""
        waits = [max(0.0, (1.0 - min(self.burst, s.tokens + (now - s.stamp) * self.rate))
                     / self.rate) for s in self._senders.values() if s.waiting]
        return min(waits) if waits else None

    def waiting(self, sender: str | None = None) -> int:
        if sender is not None:
            state = self._senders.get(sender)
            return len(state.waiting) if state else 0
        return sum(len(s.waiting) for s in self._senders.values())
