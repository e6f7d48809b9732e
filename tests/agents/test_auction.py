"""Auction resolution inside the Master: table-driven rounds, re-auctions, the work's verdict."""

import pytest

from magarro.agents.auction import (
    MAX_DISTINCT_FAILURES, AuctionError, FailureHistory, RejectReason, record_failure, resolve,
    work_failure,
)
from magarro.agents.credits import CreditLedger, TaskOutcome, apply_all
from magarro.ontology.rendering import Bid, BidChoice, OpenTask

TASKS = (OpenTask(task_id="t1", complexity=0.9), OpenTask(task_id="t2", complexity=0.5),
         OpenTask(task_id="t3", complexity=0.1))


def ledger(**credits: int) -> CreditLedger:
    """A ledger where agent X has finished `credits[X]` exact tasks (one credit each)."""
    return apply_all(CreditLedger(), [TaskOutcome.finished(a, t_est=1, t_real=1)
                                      for a, n in credits.items() for _ in range(n)])


def bid(agent, *task_ids, capacity=1, **t_est):
    """(agent, its bid): the bid term as the Master decodes it from the agent's propose."""
    return agent, Bid(work_id="w", capacity=capacity, choices=tuple(
        BidChoice(task_id=t, t_est=t_est.get(t)) for t in task_ids))


@pytest.mark.parametrize("scenario, proposals, credits, awards, rejections", [
    # CFP -> {a: t1} --> a gets t1
    ("single bidder", [bid("a", "t1")], {}, {"t1": "a"}, {}),
    # CFP -> {a: t1, b: t1} (b has more credit) --> b gets t1, a outbid
    ("conflict by credit", [bid("a", "t1"), bid("b", "t1")], {"b": 2},
     {"t1": "b"}, {"a": RejectReason.OUTBID}),
    # CFP -> {a: t1 t2, b: t1 t2} (b richer) --> b the most complex, a the next
    ("loser takes next task", [bid("a", "t1", "t2"), bid("b", "t1", "t2")], {"b": 1},
     {"t1": "b", "t2": "a"}, {}),
    # equal credit, b faster --> b
    ("tie by estimate", [bid("a", "t1", t1=5.0), bid("b", "t1", t1=3.0)], {},
     {"t1": "b"}, {"a": RejectReason.OUTBID}),
    # equal credit, no estimates --> smaller name
    ("tie by name", [bid("b", "t1"), bid("a", "t1")], {}, {"t1": "a"},
     {"b": RejectReason.OUTBID}),
    # an estimate beats no estimate
    ("estimate beats none", [bid("a", "t1"), bid("b", "t1", t1=99.0)], {}, {"t1": "b"},
     {"a": RejectReason.OUTBID}),
    # a bids for a task that is not open
    ("not open", [bid("a", "t9")], {}, {}, {"a": RejectReason.NO_OPEN_TASK}),
    # three tasks, three agents, all bid for all: most credit gets most complex
    ("three by three", [bid(x, "t3", "t2", "t1") for x in "abc"], {"a": 1, "b": 3, "c": 2},
     {"t1": "b", "t2": "c", "t3": "a"}, {}),
])
def test_resolve__round__expected_awards(scenario, proposals, credits, awards, rejections):
    result = resolve(TASKS, dict(proposals), ledger(**credits))
    assert {a.task_id: a.agent for a in result.awards} == awards, scenario
    assert {r.agent: r.reason for r in result.rejections} == rejections, scenario
    assert set(result.unassigned) == {t.task_id for t in TASKS} - set(awards)


def test_resolve__proposal_order__does_not_matter():
    proposals = [bid(x, "t1", "t2") for x in "dcba"]
    assert resolve(TASKS, dict(proposals), CreditLedger()) == resolve(
        TASKS, dict(proposals[::-1]), CreditLedger())


def test_resolve__each_task_at_most_one_agent_each_agent_one_task():
    proposals = dict(bid(x, "t1", "t2", "t3") for x in "abcdef")
    result = resolve(TASKS, proposals, CreditLedger())
    assert len({a.task_id for a in result.awards}) == len(result.awards) == 3
    assert len({a.agent for a in result.awards}) == 3
    assert len(result.rejections) == 3


def test_resolve__capacity_two__agent_takes_two_tasks():
    result = resolve(TASKS, dict([bid("a", "t1", "t2", capacity=2)]), CreditLedger())
    assert [a.task_id for a in result.awards] == ["t1", "t2"]


def test_resolve__awards__most_complex_first():
    result = resolve(TASKS, dict(bid(x, "t1", "t2", "t3") for x in "abc"), CreditLedger())
    assert [a.task_id for a in result.awards] == ["t1", "t2", "t3"]


def test_resolve__agent_that_keeps_failing__loses_its_bids():
    # a failed three times in a row: it may not bid, b (poorer than a once was) gets the task
    credits = apply_all(ledger(a=5), [TaskOutcome.failed("a")] * 3)
    result = resolve(TASKS, dict([bid("a", "t1"), bid("b", "t1")]), credits)
    assert result.winner_of("t1") == "b"
    assert result.rejections[0].agent == "a"
    assert result.rejections[0].reason is RejectReason.EXCLUDED


def test_reauction__after_failure__excludes_agent_that_failed_it():
    # t1 failed on a; CFP -> {a: t1, b: t1} with a richer --> b gets t1
    history = record_failure(FailureHistory(), "t1", "a", "render error")
    result = resolve(TASKS, dict([bid("a", "t1"), bid("b", "t1")]), ledger(a=5), history)
    assert result.winner_of("t1") == "b"
    assert [(r.agent, r.reason) for r in result.rejections] == [("a", RejectReason.FAILED_BEFORE)]


def test_reauction__failer_also_bids_other_task__may_win_that_one():
    history = record_failure(FailureHistory(), "t1", "a", "timeout")
    result = resolve(TASKS, dict([bid("a", "t1", "t2")]), CreditLedger(), history)
    assert result.winner_of("t2") == "a" and "t1" in result.unassigned


def test_work_failure__two_agents_failed__work_goes_on():
    history = record_failure(record_failure(FailureHistory(), "t1", "a", "x"), "t1", "b", "y")
    assert work_failure(history) is None


def test_work_failure__same_agent_three_times__not_three_different():
    history = FailureHistory()
    for _ in range(3):
        history = record_failure(history, "t1", "a", "x")
    assert work_failure(history) is None


def test_work_failure__three_different_agents__clear_error():
    history = FailureHistory()
    for agent, reason in [("a", "render error"), ("b", "timed out"), ("c", "vanished")]:
        history = record_failure(history, "t2", agent, reason)
    verdict = work_failure(history)
    assert MAX_DISTINCT_FAILURES == 3
    assert verdict.task_id == "t2" and verdict.failed_agents == ("a", "b", "c")
    assert "task t2 failed on 3 different agents" in verdict.message
    assert "b: timed out" in verdict.message


def test_resolve__failures_spread_over_tasks__never_three_on_one__no_verdict():
    history = FailureHistory()
    for task, agent in [("t1", "a"), ("t1", "b"), ("t2", "c"), ("t3", "a")]:
        history = record_failure(history, task, agent, "x")
    assert work_failure(history) is None


@pytest.mark.parametrize("make, match", [
    (lambda: resolve(TASKS + TASKS[:1], {}, CreditLedger()), "repeat"),
    (lambda: resolve([OpenTask(task_id="t", complexity=float("nan"))], {}, CreditLedger()),
     "complexity"),
    (lambda: resolve([OpenTask(task_id="", complexity=1.0)], {}, CreditLedger()), "id"),
    (lambda: resolve(TASKS, dict([bid("a", "t1", capacity=0)]), CreditLedger()), "capacity"),
    (lambda: resolve(TASKS, dict([bid("a", "t1", t1=-1.0)]), CreditLedger()), "positive"),
    (lambda: resolve(TASKS, dict([bid("", "t1")]), CreditLedger()), "name"),
])
def test_bad_input__clear_error(make, match):
    with pytest.raises(AuctionError, match=match):
        make()


def test_resolve__no_tasks_or_no_proposals__empty_result():
    assert resolve((), dict([bid("a", "t1")]), CreditLedger()).awards == ()
    result = resolve(TASKS, {}, CreditLedger())
    assert result.awards == () and result.unassigned == ("t1", "t2", "t3")
