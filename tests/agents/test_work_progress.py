"""The Master's bookkeeping of one work: awards, results, failures, timeouts, reuse."""

import pytest

from magarro.agents.credits import TaskEnd
from magarro.agents.work_progress import WorkProgress


def progress():
    return WorkProgress(complexity={"t0": 0.2, "t1": 0.9, "t2": 0.5})


def test_work_progress__open_tasks__most_complex_first():
    assert progress().open == ["t1", "t2", "t0"]


def test_work_progress__award_then_finish__task_done_and_credit_earned():
    p = progress()
    p.award("t1", "a", t_est=2.0, now=0.0)
    assert p.open == ["t2", "t0"] and p.busy_agents() == {"a"}
    assert p.finish("t1", "a", "tile", t_real=2.0)
    assert "t1" in p.done and p.ledger.credit("a") == pytest.approx(1.0)
    assert p.busy_agents() == set()


def test_work_progress__late_result_after_reassignment__ignored_no_duplicate_tile():
    # a: award -> times out; b: award -> finishes; a's late result must not count
    p = progress()
    p.award("t1", "a", t_est=1.0, now=0.0)
    assert p.overdue(now=1e6) == ["t1"]
    assert p.give_back("t1", "a", TaskEnd.TIMED_OUT, "silent past deadline")
    p.award("t1", "b", t_est=1.0, now=0.0)
    assert p.finish("t1", "b", "tile-b", t_real=1.0)
    assert not p.finish("t1", "a", "tile-a", t_real=1.0)
    assert p.done["t1"].result == "tile-b"
    assert p.ledger.credit("a") < 0 < p.ledger.credit("b")


def test_work_progress__three_agents_fail_one_task__work_failure_names_them():
    p = progress()
    for agent in ("a", "b", "c"):
        p.award("t0", agent, t_est=1.0, now=0.0)
        assert p.failure() is None
        p.give_back("t0", agent, TaskEnd.FAILED, "render-error")
    verdict = p.failure()
    assert verdict is not None and verdict.task_id == "t0"
    assert set(verdict.failed_agents) == {"a", "b", "c"}


def test_work_progress__busy_agent__cannot_get_a_second_task():
    p = progress()
    p.award("t1", "a", t_est=1.0)
    with pytest.raises(ValueError, match="already renders"):
        p.award("t2", "a", t_est=1.0)


def test_work_progress__reused_task__not_open_and_counts_as_done():
    p = progress()
    p.reuse("t2", "old-agent", "tile", t_est=1.0, t_real=1.5)
    assert "t2" not in p.open and p.done["t2"].reused
    with pytest.raises(ValueError, match="not open"):
        p.award("t2", "a", t_est=1.0)


def test_work_progress__award_withdrawn__task_open_again_without_penalty():
    p = progress()
    p.award("t1", "a", t_est=1.0)
    p.withdraw("t1", "a")
    assert "t1" in p.open and p.attempts["t1"] == 0 and p.ledger.credit("a") == 0


# -- the Blackboard as the journal of the model (write-through, rebuilt after a restart) ------

def _tile(work: str, task: str, t_real: float):
    from magarro.ontology.rendering import BlobRef, Rectangle, TileResult, TileSpec

    return TileResult(work_id=work, task_id=task, t_real=t_real,
                      spec=TileSpec(scene_sha256="1" * 64, image_width=4, image_height=4,
                                    rect=Rectangle(x=0, y=0, width=4, height=4), spp=1,
                                    max_depth=3, seed=1, variant="scalar_rgb"),
                      tile=BlobRef(url="http://127.0.0.1:1/b", sha256="0" * 64, size=1),
                      region=Rectangle(x=0, y=0, width=4, height=4))


def test_work_progress__each_change__returns_the_journal_write_that_records_it():
    from magarro.ontology.blackboard import BbAssign, BbRelease, BbWriteReal

    p = WorkProgress(complexity={"t0": 0.2, "t1": 0.9}, work_id="w")
    assert p.award("t1", "a", t_est=1.0, now=0.0) == BbAssign(id_work="w", id_task="t1",
                                                              agent="a")
    tile = _tile("w", "t1", 1.5)
    assert p.finish("t1", "a", tile, t_real=1.5) == BbWriteReal(
        id_work="w", id_task="t1", t_real=1.5, agent="a", result=tile)
    assert p.finish("t1", "a", tile, t_real=1.5) is None        # not assigned: no entry
    p.award("t0", "a", t_est=1.0, now=0.0)
    assert p.give_back("t0", "a", TaskEnd.FAILED, "oops") == BbRelease(
        id_work="w", id_task="t0", reason="oops", give_up=False)
    for agent in ("b", "c"):                                    # the third agent gives it up
        p.award("t0", agent, t_est=1.0, now=0.0)
        release = p.give_back("t0", agent, TaskEnd.FAILED, "oops")
    assert release.give_up and p.failure() is not None
    assert p.give_back("t0", "z", TaskEnd.FAILED, "not its task") is None


def test_work_progress__journal_replayed_on_sqlite__restart_rebuilds_the_same_model():
    # one Master: awards t0 and t1, t1's tile accepted, then it stops with t0 assigned; every
    # journal write applied to a real Blackboard store; a restarted Master restores from its
    # rows: t1 reused with its tile and T_real, t0 released (open again)
    from magarro.agents.blackboard_store import BlackboardStore
    from magarro.ontology.blackboard import BbCreateWork, BbTask, TaskState

    store = BlackboardStore(":memory:")
    tasks = {"t0": 0.2, "t1": 0.9}
    store.apply(BbCreateWork(id_work="w", tasks=tuple(
        BbTask(id_task=t, size=16, complexity=c) for t, c in tasks.items())), "master")
    first = WorkProgress(complexity=dict(tasks), work_id="w")
    store.apply(first.award("t1", "a@h", t_est=1.0, now=0.0), "master")
    store.apply(first.award("t0", "b@h", t_est=1.0, now=0.0), "master")
    tile = _tile("w", "t1", 2.5)
    store.apply(first.finish("t1", "a@h", tile, t_real=2.5), "master")

    second = WorkProgress(complexity=dict(tasks), work_id="w")
    releases = second.restore(store.rows("w"))
    assert set(second.done) == {"t1"} and second.done["t1"].result == tile
    assert second.done["t1"].t_real == 2.5 and second.done["t1"].reused
    assert [r.id_task for r in releases] == ["t0"]
    store.apply(releases[0], "master")
    assert second.open == ["t0"] and store.row("w", "t0").state is TaskState.OPEN
    assert store.row("w", "t1").agent == "a@h" and store.row("w", "t1").t_real == 2.5
