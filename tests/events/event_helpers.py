"""Helpers of the event tests: a counter of the ACL messages one agent exchanges with another,
and the test's own wait for a condition."""

from __future__ import annotations

import asyncio
import time

from magarro.platform import codec


class Traffic:
    """Every ACL message `agent` sends to or receives from `peer` (bare JIDs), with its time."""

    def __init__(self, agent, peer: str) -> None:
        self.seen: list[tuple[float, str, str]] = []   # (monotonic, "sent"|"received", perf.)
        peer = peer.split("/")[0]
        send, dispatch = agent.send_acl, agent.dispatch

        async def send_acl(msg):
            if any(r.split("/")[0] == peer for r in msg.receivers):
                self.seen.append((time.monotonic(), "sent", str(msg.performative)))
            return await send(msg)

        def dispatched(msg):
            if str(msg.sender).split("/")[0] == peer:
                try:
                    performative = str(codec.from_spade(msg).acl.performative)
                except codec.CodecError:
                    performative = "?"
                self.seen.append((time.monotonic(), "received", performative))
            return dispatch(msg)

        agent.send_acl, agent.dispatch = send_acl, dispatched

    def since(self, t: float) -> list[tuple[float, str, str]]:
        return [s for s in self.seen if s[0] >= t]


async def until(predicate, timeout: float, what: str, step: float = 0.01) -> float:
    """Seconds until `predicate()` holds (checked every `step`: the test's own watch, not the
    code's); AssertionError naming `what` after `timeout`."""
    started = time.monotonic()
    while not predicate():
        if time.monotonic() - started > timeout:
            raise AssertionError(f"not within {timeout} s: {what}")
        await asyncio.sleep(step)
    return time.monotonic() - started
