"""The Blackboard agent in one process over the embedded XMPP server: queries and writes."""

import pytest

from magarro.agents.blackboard import BlackboardAgent, fit_page
from magarro.ontology.blackboard import (
    BbAssign, BbCreateWork, BbError, BbErrorReason, BbQuery, BbRow, BbRows, BbTask,
    BbWriteEstimate, BbWriteReal, Order, TaskState,
)
from magarro.platform.agent import FipaAgent

BB = "magarro-blackboard"
TASKS = (BbTask(id_task="t1", size=64, complexity=0.3), BbTask(id_task="t2", size=64,
                                                              complexity=0.8))


@pytest.fixture
async def trio(embedded_xmpp, tmp_path):
    agents = []
    master = FipaAgent(j := embedded_xmpp.unique_jid("master"), embedded_xmpp.password_for(j),
                       port=embedded_xmpp.port)
    render = FipaAgent(j := embedded_xmpp.unique_jid("render"), embedded_xmpp.password_for(j),
                       port=embedded_xmpp.port)
    board = BlackboardAgent(j := embedded_xmpp.unique_jid("bb"), embedded_xmpp.password_for(j),
                            port=embedded_xmpp.port, db_path=tmp_path / "bb.sqlite",
                            masters=[str(master.jid)])
    for agent in (board, master, render):
        await agent.start(auto_register=True)
        agents.append(agent)
    yield board, master, render
    for agent in agents:
        await agent.stop()


async def test_blackboard_agent__workflow__query_and_writes_by_acl(trio):
    # master: request create-work, assign t2 to render; render: estimate, write-real; query open
    board, master, render = trio
    created = await master.request(board.address, BbCreateWork(id_work="w1", tasks=TASKS),
                                   ontology=BB, timeout=10)
    assert created.ok and len(created.content.rows) == 2
    assert (await master.request(board.address, BbAssign(id_work="w1", id_task="t2",
                                                         agent=render.address),
                                 ontology=BB, timeout=10)).ok
    assert (await render.request(board.address, BbWriteEstimate(id_work="w1", id_task="t2",
                                                                t_est=0.4),
                                 ontology=BB, timeout=10)).ok
    done = await render.request(board.address, BbWriteReal(id_work="w1", id_task="t2",
                                                           t_real=0.5), ontology=BB, timeout=10)
    assert done.ok and done.content.rows[0].state is TaskState.DONE
    answer = await master.query(board.address, BbQuery(id_work="w1", order=Order.COMPLEXITY_DESC),
                                ontology=BB, timeout=10)
    assert answer.ok and [(r.id_task, r.state, r.agent) for r in answer.content.rows] == [
        ("t2", TaskState.DONE, render.address), ("t1", TaskState.OPEN, None)]


async def test_blackboard_agent__t_real_from_other_agent__failure_unauthorised(trio):
    board, master, render = trio
    await master.request(board.address, BbCreateWork(id_work="w2", tasks=TASKS), ontology=BB,
                         timeout=10)
    await master.request(board.address, BbAssign(id_work="w2", id_task="t1", agent="x@localhost"),
                         ontology=BB, timeout=10)
    outcome = await render.request(board.address, BbWriteReal(id_work="w2", id_task="t1",
                                                              t_real=1.0), ontology=BB, timeout=10)
    assert outcome.kind == "failed"
    assert outcome.content == BbError(reason=BbErrorReason.UNAUTHORISED, detail=outcome.content.detail)


async def test_blackboard_agent__assign_by_non_master__refused(trio):
    board, _, render = trio
    outcome = await render.request(board.address, BbCreateWork(id_work="w3", tasks=TASKS),
                                   ontology=BB, timeout=10)
    assert outcome.kind == "refused" and outcome.content.reason is BbErrorReason.UNAUTHORISED


def test_fit_page__rows_too_big__cut_with_next_offset():
    rows = tuple(BbRow(id_work="w", id_task=f"t{i}", size=1, complexity=0.5) for i in range(100))
    page = fit_page(BbRows(rows=rows, total=100), 0, budget=2000)
    assert 0 < len(page.rows) < 100 and page.next_offset == len(page.rows)
    assert fit_page(BbRows(rows=rows[:3], total=3), 0).next_offset is None


async def test_blackboard_agent__master_journals_t_real_for_the_assignee__others_may_not(trio):
    # master: assign t1 to render, then write-real naming render (the tile it accepted) -> done
    # by render; render naming another agent for t2 -> refused unauthorised
    board, master, render = trio
    await master.request(board.address, BbCreateWork(id_work="w4", tasks=TASKS), ontology=BB,
                         timeout=10)
    for task in ("t1", "t2"):
        await master.request(board.address, BbAssign(id_work="w4", id_task=task,
                                                     agent=render.address),
                             ontology=BB, timeout=10)
    done = await master.request(board.address, BbWriteReal(id_work="w4", id_task="t1",
                                                           t_real=0.7, agent=render.address),
                                ontology=BB, timeout=10)
    assert done.ok and done.content.rows[0].state is TaskState.DONE
    assert done.content.rows[0].agent == render.address and done.content.rows[0].t_real == 0.7
    forged = await render.request(board.address, BbWriteReal(id_work="w4", id_task="t2",
                                                             t_real=0.1, agent="x@localhost"),
                                  ontology=BB, timeout=10)
    assert forged.kind == "refused" and forged.content.reason is BbErrorReason.UNAUTHORISED
