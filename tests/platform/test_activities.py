"""An agent's own activities (platform/activities.py) on a real SPADE agent of the embedded
server: run once, run every period past a failing run, killed."""

from __future__ import annotations

import asyncio

import pytest

from magarro.platform.activities import run_every, run_once
from magarro.platform.agent import FipaAgent

pytestmark = pytest.mark.timeout(30)


async def test_activities__once_and_every__run_survive_a_failure_and_stop_when_killed(
        embedded_xmpp, caplog):
    ep = embedded_xmpp
    jid = ep.unique_jid("activities")
    agent = FipaAgent(jid, ep.password_for(jid), port=ep.port)
    await asyncio.wait_for(agent.start(auto_register=True), 15)
    try:
        once, runs = [], []

        async def note_once():
            once.append(1)

        async def tick():
            runs.append(1)
            if len(runs) == 1:
                raise RuntimeError("the first sweep fails")

        run_once(agent, note_once)
        ticking = run_every(agent, 0.05, tick)
        for _ in range(100):
            if len(runs) >= 3:
                break
            await asyncio.sleep(0.05)
        assert once == [1] and len(runs) >= 3       # the failed first run did not stop it
        assert "the first sweep fails" in caplog.text
        ticking.kill()
        await asyncio.sleep(0.1)
        seen = len(runs)
        await asyncio.sleep(0.2)
        assert len(runs) == seen and ticking.done
        with pytest.raises(ValueError, match="positive period"):
            run_every(agent, 0, tick)
    finally:
        await agent.stop()
