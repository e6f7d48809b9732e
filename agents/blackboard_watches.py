"""The Blackboard's subscriptions to works' progress (`bb-watch`), as a bounded registry (no I/O).

Bounds: at most `per_work` subscriptions to one work (a newer one replaces the oldest, which is
told: on a server that never says a session ended, pyjabber, the oldest is the likeliest to be
gone) and `total` in all (beyond that a new one is refused). A subscription ends by cancel, by
its subscriber's session ending (presence), by its lease, or by being replaced.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

PER_WORK = 8
TOTAL = 1024


def bare(jid: str) -> str:
    return jid.split("/", 1)[0]


@dataclass(eq=False)
class Watch:
    work: str
    subscription: Any             # the responder's Subscription (key, subscriber, notify, end)
    expires: float                # monotonic
    last: Any = None              # the last bb-progress sent
    timer: Any = field(default=None, repr=False)   # the lease's loop timer

    @property
    def key(self) -> tuple[str, str]:
        return self.subscription.key

    @property
    def subscriber(self) -> str:
        return bare(self.subscription.subscriber)


class TooMany(Exception):
    pass


class Watches:
    def __init__(self, *, per_work: int = PER_WORK, total: int = TOTAL) -> None:
        self.per_work, self.total = per_work, total
        self.by_work: dict[str, list[Watch]] = {}

    def __len__(self) -> int:
        return sum(len(w) for w in self.by_work.values())

    def of(self, work: str) -> list[Watch]:
        return list(self.by_work.get(work, ()))

    def add(self, watch: Watch) -> list[Watch]:
        """Adds `watch`; the watches it replaces (to be told). TooMany beyond `total`."""
        if len(self) >= self.total:
            raise TooMany(f"the Blackboard holds {self.total} progress subscriptions already")
        watches = self.by_work.setdefault(watch.work, [])
        watches.append(watch)
        replaced = watches[: max(0, len(watches) - self.per_work)]
        del watches[: len(replaced)]
        return replaced

    def remove(self, key: tuple[str, str]) -> Watch | None:
        for work, watches in list(self.by_work.items()):
            for watch in watches:
                if watch.key == key:
                    watches.remove(watch)
                    if not watches:
                        del self.by_work[work]
                    return watch
        return None

    def of_subscriber(self, jid: str) -> list[Watch]:
        return [w for ws in self.by_work.values() for w in ws if w.subscriber == bare(jid)]
