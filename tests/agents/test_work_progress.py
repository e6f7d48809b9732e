"""The Master's bookkeeping of one work: awards, results, failures, timeouts, reuse."""

import pytest

from magarro.agents.credits import Outcome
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
    assert p.give_back("t1", "a", Outcome.TIMED_OUT, "silent past deadline")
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
        p.give_back("t0", agent, Outcome.FAILED, "render-error")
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
