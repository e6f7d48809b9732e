"""Agents on the session's XMPP servers (both, through the `xmpp` fixture), stopped after each
test (helpers: event_helpers.py)."""

from __future__ import annotations

import asyncio

import pytest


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
