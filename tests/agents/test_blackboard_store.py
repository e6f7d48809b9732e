"""The Blackboard's SQLite table: the seven fields, the state table, who may write, restarts."""

import asyncio
import hashlib
import math
import threading

import pytest

from magarro.agents.blackboard_store import AsyncBlackboardStore, BlackboardError, BlackboardStore
from magarro.ontology.blackboard import (
    BbAssign, BbCreateWork, BbErrorReason, BbQuery, BbRelease, BbTask, BbWriteEstimate,
    BbWriteReal, Order, TaskState,
)
from magarro.ontology.rendering import BlobRef, Rectangle, TileResult, TileSpec

A, B, M = "render-a@localhost", "render-b@localhost", "master@localhost"
TASKS = (BbTask(id_task="t1", size=256, complexity=0.2),
         BbTask(id_task="t2", size=128, complexity=0.9),
         BbTask(id_task="t3", size=512, complexity=0.5))
SHA = hashlib.sha256(b"s").hexdigest()


def _result(task="t2"):
    spec = TileSpec(scene_sha256=SHA, image_width=32, image_height=32,
                    rect=Rectangle(x=0, y=0, width=8, height=16), spp=4, max_depth=3, seed=1,
                    variant="scalar_rgb")
    return TileResult(work_id="w1", task_id=task, spec=spec, t_real=1.5,
                      tile=BlobRef(url=f"http://127.0.0.1:1/blobs/{SHA}", sha256=SHA, size=1))


@pytest.fixture
def board(tmp_path):
    store = BlackboardStore(tmp_path / "bb.sqlite")
    store.create_work("w1", TASKS)
    yield store
    store.close()


def _fails(reason, call, *args, **kwargs):
    with pytest.raises(BlackboardError) as error:
        call(*args, **kwargs)
    assert error.value.reason is reason, error.value
    return error.value


def test_create_work__rows_open_with_seven_fields(board):
    row = board.row("w1", "t2")
    assert (row.id_work, row.id_task, row.size, row.complexity) == ("w1", "t2", 128, 0.9)
    assert (row.t_est, row.t_real, row.agent, row.state, row.attempts) == (
        None, None, None, TaskState.OPEN, 0)


def test_query__open_by_complexity__most_complex_first(board):
    rows = board.query(BbQuery(id_work="w1", state=TaskState.OPEN,
                               order=Order.COMPLEXITY_DESC)).rows
    assert [r.id_task for r in rows] == ["t2", "t3", "t1"]


def test_query__by_task_and_by_work(board):
    assert [r.id_task for r in board.query(BbQuery(id_work="w1", id_task="t3")).rows] == ["t3"]
    assert [r.id_task for r in board.query(BbQuery(id_work="w1")).rows] == ["t1", "t2", "t3"]
    assert board.query(BbQuery(id_work="nope")).rows == ()


def test_query__limit_and_offset__pages_with_next_offset(board):
    first = board.query(BbQuery(id_work="w1", limit=2))
    assert [r.id_task for r in first.rows] == ["t1", "t2"]
    assert (first.total, first.next_offset) == (3, 2)
    last = board.query(BbQuery(id_work="w1", limit=2, offset=first.next_offset))
    assert [r.id_task for r in last.rows] == ["t3"] and last.next_offset is None


def test_workflow__estimate_assign_real__done_with_result(board):
    board.write_estimate("w1", "t2", agent=A, t_est=1.2)
    row = board.assign("w1", "t2", A)
    assert (row.state, row.agent, row.attempts) == (TaskState.ASSIGNED, A, 1)
    row = board.write_real("w1", "t2", agent=A, t_real=1.4, result=_result())
    assert (row.state, row.t_est, row.t_real, row.result) == (TaskState.DONE, 1.2, 1.4, _result())


def test_write_real__other_agent__unauthorised_row_unchanged(board):
    # t2 assigned to A; B writes T_real --> unauthorised
    board.assign("w1", "t2", A)
    error = _fails(BbErrorReason.UNAUTHORISED, board.write_real, "w1", "t2", agent=B, t_real=1.0)
    assert "only the assigned agent" in error.detail
    assert board.row("w1", "t2").state is TaskState.ASSIGNED


def test_write_real__task_not_assigned__wrong_state(board):
    _fails(BbErrorReason.WRONG_STATE, board.write_real, "w1", "t1", agent=A, t_real=1.0)


def test_write_real__after_done_by_other__unauthorised(board):
    board.assign("w1", "t2", A)
    board.write_real("w1", "t2", agent=A, t_real=1.0)
    _fails(BbErrorReason.UNAUTHORISED, board.write_real, "w1", "t2", agent=B, t_real=9.0)


def test_write_real__retry_by_same_agent__first_write_stands(board):
    board.assign("w1", "t2", A)
    board.write_real("w1", "t2", agent=A, t_real=1.0)
    assert board.write_real("w1", "t2", agent=A, t_real=2.0).t_real == 1.0


def test_write_estimate__assigned_to_other__unauthorised(board):
    board.assign("w1", "t2", A)
    _fails(BbErrorReason.UNAUTHORISED, board.write_estimate, "w1", "t2", agent=B, t_est=1.0)
    assert board.write_estimate("w1", "t2", agent=A, t_est=3.0).t_est == 3.0


def test_assign__twice__wrong_state(board):
    board.assign("w1", "t2", A)
    error = _fails(BbErrorReason.WRONG_STATE, board.assign, "w1", "t2", B)
    assert A in error.detail


def test_release__failed_agent__task_open_again_attempts_kept(board):
    # t2: assign A -> A fails -> release -> assign B: attempts 2, Agent B
    board.assign("w1", "t2", A)
    row = board.release("w1", "t2")
    assert (row.state, row.agent, row.attempts) == (TaskState.OPEN, None, 1)
    assert board.assign("w1", "t2", B).attempts == 2
    _fails(BbErrorReason.UNAUTHORISED, board.write_real, "w1", "t2", agent=A, t_real=1.0)


def test_release__give_up__failed_and_final(board):
    assert board.release("w1", "t1", give_up=True).state is TaskState.FAILED
    _fails(BbErrorReason.WRONG_STATE, board.assign, "w1", "t1", A)
    _fails(BbErrorReason.WRONG_STATE, board.release, "w1", "t1")


@pytest.mark.parametrize("bad", [0, -1.0, math.nan, math.inf, True])
def test_times__not_positive_finite__bad_value(board, bad):
    _fails(BbErrorReason.BAD_VALUE, board.write_estimate, "w1", "t1", agent=A, t_est=bad)
    board.assign("w1", "t1", A) if board.row("w1", "t1").state is TaskState.OPEN else None
    _fails(BbErrorReason.BAD_VALUE, board.write_real, "w1", "t1", agent=A, t_real=bad)


def test_unknown_work_or_task__named_errors(board):
    _fails(BbErrorReason.UNKNOWN_WORK, board.assign, "w9", "t1", A)
    _fails(BbErrorReason.UNKNOWN_TASK, board.assign, "w1", "t9", A)


def test_create_work__again_same_tasks__no_op_keeps_progress(board):
    board.assign("w1", "t2", A)
    rows = board.create_work("w1", TASKS[::-1])
    assert {r.id_task: r.state for r in rows}["t2"] is TaskState.ASSIGNED


def test_create_work__again_other_tasks__conflict(board):
    _fails(BbErrorReason.CONFLICT, board.create_work, "w1", TASKS[:2])
    _fails(BbErrorReason.BAD_VALUE, board.create_work, "w2", TASKS[:1] * 2)


def test_write_real__result_of_other_task__bad_value(board):
    board.assign("w1", "t2", A)
    _fails(BbErrorReason.BAD_VALUE, board.write_real, "w1", "t2", agent=A, t_real=1.0,
           result=_result("t3"))


def test_restart__finished_work_found_with_results(tmp_path):
    # a Master that restarts creates the same work again and finds t2 done with its tile
    store = BlackboardStore(tmp_path / "bb.sqlite")
    store.create_work("w1", TASKS)
    store.assign("w1", "t2", A)
    store.write_real("w1", "t2", agent=A, t_real=1.5, result=_result())
    store.assign("w1", "t3", B)
    store.close()
    reopened = BlackboardStore(tmp_path / "bb.sqlite")
    rows = {r.id_task: r for r in reopened.create_work("w1", TASKS)}
    assert rows["t2"].state is TaskState.DONE and rows["t2"].result == _result()
    assert rows["t3"].state is TaskState.ASSIGNED and rows["t1"].state is TaskState.OPEN
    reopened.close()


def test_apply__write_terms__writer_is_the_sender(board):
    board.apply(BbAssign(id_work="w1", id_task="t2", agent=A), M)
    board.apply(BbWriteEstimate(id_work="w1", id_task="t2", t_est=0.7), A)
    _fails(BbErrorReason.UNAUTHORISED, board.apply,
           BbWriteReal(id_work="w1", id_task="t2", t_real=0.8), B)
    done = board.apply(BbWriteReal(id_work="w1", id_task="t2", t_real=0.8), A)
    assert done.rows[0].state is TaskState.DONE
    assert board.apply(BbRelease(id_work="w1", id_task="t1", give_up=True), M).rows[0].state \
        is TaskState.FAILED
    assert len(board.apply(BbCreateWork(id_work="w1", tasks=TASKS), M).rows) == 3
    _fails(BbErrorReason.BAD_VALUE, board.apply, BbQuery(id_work="w1"), M)


async def test_async_store__calls_run_off_the_event_loop_thread(tmp_path):
    store = await AsyncBlackboardStore.open(tmp_path / "bb.sqlite")
    loop_thread = threading.get_ident()
    seen = []
    original = store._store.assign

    def spy(*args, **kwargs):
        seen.append(threading.get_ident())
        return original(*args, **kwargs)

    store._store.assign = spy
    await store.create_work("w1", TASKS)
    rows = await asyncio.gather(*(store.assign("w1", t.id_task, A) for t in TASKS))
    assert all(r.state is TaskState.ASSIGNED for r in rows)
    assert seen and loop_thread not in seen and len(set(seen)) == 1
    assert (await store.write_real("w1", "t1", agent=A, t_real=1.0)).state is TaskState.DONE
    assert (await store.query(BbQuery(id_work="w1", state=TaskState.DONE))).total == 1
    await store.close()


def test_store__200_estimates__each_call_under_50_ms(tmp_path):
    import time
    store = BlackboardStore(tmp_path / "bb.sqlite")
    tasks = [BbTask(id_task=f"t{i}", size=1, complexity=i / 1000) for i in range(200)]
    store.create_work("w1", tasks)
    started = time.perf_counter()
    for task in tasks:
        store.write_estimate("w1", task.id_task, agent=A, t_est=1.0)
    per_call = (time.perf_counter() - started) / len(tasks)
    store.close()
    assert per_call < 0.05
