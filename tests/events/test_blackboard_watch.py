"""fipa-subscribe to a work's progress at the Blackboard (`bb-watch`), on both XMPP servers: the
client's progress comes from it, not from a poll."""

from __future__ import annotations

import asyncio
import time

import pytest
from event_helpers import Traffic, until

from magarro.agents.blackboard import BlackboardAgent
from magarro.agents.blackboard_watches import TooMany, Watch, Watches
from magarro.agents.client import Progress, RenderClient
from magarro.ontology.blackboard import (
    BbAddPass, BbAssign, BbCreateWork, BbError, BbErrorReason, BbProgress, BbTask, BbWatch, BbWriteReal,
)
from magarro.ontology.rendering import BlobRef, WorkRequest
from magarro.platform.agent import FipaAgent

BB = "magarro-blackboard"
TASKS = (BbTask(id_task="t1", size=64, complexity=0.3),
         BbTask(id_task="t2", size=64, complexity=0.8))


@pytest.fixture
async def board(started, tmp_path):
    master = await started(FipaAgent, "master")
    bb = await started(BlackboardAgent, "bb", db_path=tmp_path / "bb.sqlite",
                       masters=[master.address])
    return bb, master


async def _subscribe(agent, bb, work, **watch):
    notes: list[tuple[float, object]] = []
    handle = await agent.subscribe(bb.address, BbWatch(id_work=work, **watch), ontology=BB,
                                   on_inform=lambda i: notes.append((time.monotonic(),
                                                                     i.content)))
    return handle, notes


async def test_bb_watch__each_write__progress_informed_within_0_2_s(board, started):
    # watcher: subscribe bb-watch w -> agree, inform (0 tasks: analysis); master: create-work,
    # assign -> one inform after each, within 0.2 s of the write's answer
    bb, master = board
    watcher = await started(FipaAgent, "watcher")
    handle, notes = await _subscribe(watcher, bb, "w1")
    assert handle.active
    await until(lambda: notes, 2, "the progress at once")
    assert notes[0][1] == BbProgress(id_work="w1")
    for write, expected in (
            (BbCreateWork(id_work="w1", tasks=TASKS), BbProgress(id_work="w1", total=2, open=2)),
            (BbAssign(id_work="w1", id_task="t2", agent=watcher.address),
             BbProgress(id_work="w1", total=2, open=1, assigned=1))):
        count = len(notes)
        sent = time.monotonic()
        assert (await master.request(bb.address, write, ontology=BB, timeout=10)).ok
        written = time.monotonic()
        await until(lambda: len(notes) > count, 2, f"an inform after {type(write).__name__}")
        at, progress = notes[-1]
        # pushed as the Blackboard answers the write: within 0.2 s of the answer, or of its
        # round trip when that is longer (the load)
        assert progress == expected and at - written < max(0.2, written - sent)
    await handle.cancel()


async def test_client_progress__writes__statuses_follow_without_polling(board, started):
    # RenderClient._watch over the real Blackboard: analysis -> profiling -> rendering ->
    # composing, each status within 0.2 s of its write; no message to the Blackboard in between
    bb, master = board
    client = RenderClient.__new__(RenderClient)
    client.agent = await started(FipaAgent, "user")
    client.jids = {"blackboard": bb.address}
    traffic = Traffic(client.agent, bb.address)
    statuses: list[tuple[float, Progress]] = []
    work = WorkRequest(work_id="w2", scene=BlobRef(sha256="0" * 64, size=1, url="http://x/0"))
    watcher = asyncio.ensure_future(client._watch(
        work, lambda s: statuses.append((time.monotonic(), s)), lease=60))
    try:
        await until(lambda: statuses, 3, "the first status")
        assert statuses[-1][1].phase == "analysis"
        for write, phase in ((BbCreateWork(id_work="w2", tasks=TASKS), "profiling"),
                             (BbAssign(id_work="w2", id_task="t1", agent=client.agent.address),
                              "rendering")):
            sent = time.monotonic()
            assert (await master.request(bb.address, write, ontology=BB, timeout=10)).ok
            written = time.monotonic()
            await until(lambda: statuses[-1][1].phase == phase, 2, phase)
            assert next(at for at, s in statuses if s.phase == phase) - written < max(
                0.2, written - sent)
        quiet_from = time.monotonic()
        await asyncio.sleep(1.6)   # longer than the 1 s poll this replaced
        assert traffic.since(quiet_from) == []        # the clock ticks, nothing is asked
        assert len([s for at, s in statuses if at >= quiet_from]) >= 1   # the clock
        assert (await client.agent.request(bb.address, BbWriteReal(id_work="w2", id_task="t1",
                                                                   t_real=0.5),
                                           ontology=BB, timeout=10)).ok
        await until(lambda: statuses[-1][1].done == 1, 2, "the tile counted")
    finally:
        watcher.cancel()
        await asyncio.gather(watcher, return_exceptions=True)
    await until(lambda: not bb.watches.of("w2"), 3, "the client's subscription cancelled")


async def test_client_progress__top_up_pass__tasks_and_passes_counted_apart(board, started):
    # RenderClient._watch over the real Blackboard: 2 tasks, t1 done, then the Master adds
    # t1's top-up pass (row t1:p1) and it is rendered: the statuses read 1/2 tasks + 0/1
    # passes, then + 1/1, and never 3 tasks (the rows read back, agents/progress_line)
    bb, master = board
    client = RenderClient.__new__(RenderClient)
    client.agent = await started(FipaAgent, "user")
    client.jids = {"blackboard": bb.address}
    statuses: list[Progress] = []
    work = WorkRequest(work_id="w5", scene=BlobRef(sha256="0" * 64, size=1, url="http://x/0"))
    watcher = asyncio.ensure_future(client._watch(work, statuses.append, lease=60))
    shown = lambda: (statuses[-1].done, statuses[-1].total, statuses[-1].passes_done,  # noqa: E731
                     statuses[-1].passes)
    user = client.agent

    async def write(agent, content):
        assert (await agent.request(bb.address, content, ontology=BB, timeout=10)).ok

    try:
        await write(master, BbCreateWork(id_work="w5", tasks=TASKS))
        await until(lambda: statuses and statuses[-1].total == 2, 5, "the work's 2 tasks")
        await write(master, BbAssign(id_work="w5", id_task="t1", agent=user.address))
        await write(user, BbWriteReal(id_work="w5", id_task="t1", t_real=0.5))
        await write(master, BbAddPass(id_work="w5", id_task="t1", pass_index=1))
        await until(lambda: shown() == (1, 2, 0, 1), 5, "1/2 tasks + 0/1 passes")
        await write(master, BbAssign(id_work="w5", id_task="t1:p1", agent=user.address))
        await write(user, BbWriteReal(id_work="w5", id_task="t1:p1", t_real=0.5))
        await until(lambda: shown() == (1, 2, 1, 1), 5, "1/2 tasks + 1/1 passes")
        assert all(s.total <= 2 for s in statuses)      # the pass never counted as a task
    finally:
        watcher.cancel()
        await asyncio.gather(watcher, return_exceptions=True)


async def test_bb_watch__lease_runs_out__failure_subscription_ended(board, started):
    bb, _ = board
    watcher = await started(FipaAgent, "leased")
    handle, _ = await _subscribe(watcher, bb, "w3", lease=0.5)
    outcome = await asyncio.wait_for(asyncio.shield(handle.ended), 5)
    assert outcome.kind == "failed"
    assert outcome.content.reason is BbErrorReason.SUBSCRIPTION_ENDED
    assert "lease" in outcome.content.detail and not bb.watches.of("w3")


async def test_bb_watch__subscriber_cancels__blackboard_forgets_it(board, started):
    bb, _ = board
    watcher = await started(FipaAgent, "canceller")
    handle, _ = await _subscribe(watcher, bb, "w4")
    assert len(bb.watches.of("w4")) == 1
    assert (await handle.cancel()).kind in ("cancelled", "done")
    await until(lambda: not bb.watches.of("w4"), 2, "the watch removed")


@pytest.mark.prosody
@pytest.mark.parametrize("xmpp", ["prosody"], indirect=True)
async def test_bb_watch__subscribers_session_ends__subscription_ends_with_it(board, started):
    # Prosody tells the Blackboard (directed presence) when the subscriber's session ends;
    # pyjabber never does: there the lease and the per-work bound end it
    bb, _ = board
    watcher = await started(FipaAgent, "leaver")
    watcher.client.send_presence(pto=bb.address)
    await _subscribe(watcher, bb, "w5")
    assert len(bb.watches.of("w5")) == 1
    await watcher.stop()
    await until(lambda: not bb.watches.of("w5"), 5, "the watch ended with the session")


async def test_bb_watch__more_than_the_bound__oldest_replaced_and_told(board, started):
    bb, _ = board
    bb.watches.per_work = 2
    watcher = await started(FipaAgent, "crowd")
    handles = [(await _subscribe(watcher, bb, "w6"))[0] for _ in range(3)]
    outcome = await asyncio.wait_for(asyncio.shield(handles[0].ended), 5)
    assert outcome.kind == "failed" and "replaced" in outcome.content.detail
    assert [h.active for h in handles[1:]] == [True, True]
    assert len(bb.watches.of("w6")) == 2


def test_watches__total_bound__refused_beyond():
    class Sub:
        def __init__(self, n):
            self.key, self.subscriber = (f"c{n}", "a@h"), "a@h/r"

    watches = Watches(per_work=8, total=2)
    watches.add(Watch("w", Sub(1), 0.0))
    watches.add(Watch("v", Sub(2), 0.0))
    with pytest.raises(TooMany):
        watches.add(Watch("w", Sub(3), 0.0))
    assert [w.key for w in watches.of_subscriber("a@h")] == [("c1", "a@h"), ("c2", "a@h")]
    assert watches.remove(("c1", "a@h")) is not None and watches.of("w") == []


async def test_bb_watch__not_a_watch__refused_naming_it(board, started):
    bb, _ = board
    watcher = await started(FipaAgent, "wrong")
    handle = await watcher.subscribe(bb.address, BbTask(id_task="x", size=1, complexity=0.1),
                                     ontology=BB)
    assert handle.outcome.kind == "refused"
    assert isinstance(handle.outcome.content, BbError)
    assert handle.outcome.content.reason is BbErrorReason.BAD_VALUE
