"""Agents on the session's XMPP servers (both, through the `xmpp` fixture), stopped after each
test, and a counter of the ACL messages one agent exchanges with another."""

from __future__ import annotations

import asyncio
import time

import pytest

from magarro.platform import codec


@pytest.fixture
async def started(xmpp):
    """`await started(AgentClass, prefix, **kwargs)`: a started agent with a fresh JID. It is
    taken out of SPADE's in-process registry, so that what the agents of one test say to each
    other goes through the XMPP server (as between processes), not from object to object."""
    agents = []

    async def start(cls, prefix: str, **kwargs):
        jid = xmpp.unique_jid(prefix)
        agent = cls(jid, xmpp.password_for(jid), port=xmpp.port, **kwargs)
        await agent.start(auto_register=True)
        agent.container.unregister(agent.jid)
        agents.append(agent)
        return agent

    yield start
    for agent in reversed(agents):
        try:
            await asyncio.wait_for(agent.stop(), 5)
        except Exception:  # noqa: BLE001 (a test may have stopped it already)
            pass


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
