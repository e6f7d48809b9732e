"""The render agent's bidding and profiling policy: pure functions, no SPADE, no Mitsuba."""

import math

import pytest

from magarro.agents.adaptation import AdaptationError
from magarro.agents.bidding import (
    BUSY, CALL_OVERHEAD_S, MAX_CHOICES, NO_TASK, NOT_LOADED, decide_bid, profile_spp,
    profiled_cost, task_cost,
)
from magarro.ontology.rendering import CallForBids, OpenTask, check


def _cfp(*tasks, work="w1"):
    return CallForBids(work_id=work, tasks=tuple(OpenTask(task_id=i, complexity=c, t_est=t)
                                                 for i, c, t in tasks))


def test_decide_bid__five_open_tasks__three_most_complex_first():
    cfp = _cfp(("t1", 0.2, 1.0), ("t2", 0.9, 2.0), ("t3", 0.5, 3.0), ("t4", 0.7, 4.0),
               ("t5", 0.1, 5.0))
    decision = decide_bid(cfp, busy=False, loaded_works={"w1"}, vcp=2.0)
    assert decision.refusal is None
    assert [c.task_id for c in decision.bid.choices] == ["t2", "t4", "t3"]
    assert [c.t_est for c in decision.bid.choices] == [1.0, 2.0, 1.5]   # cost / V_cp
    assert len(decision.bid.choices) == MAX_CHOICES
    check(decision.bid)


def test_decide_bid__equal_complexity__ordered_by_task_id():
    cfp = _cfp(("b", 0.5, 1.0), ("a", 0.5, 1.0))
    decision = decide_bid(cfp, busy=False, loaded_works={"w1"}, vcp=1.0)
    assert [c.task_id for c in decision.bid.choices] == ["a", "b"]


def test_decide_bid__busy__refused_even_when_loaded():
    decision = decide_bid(_cfp(("t1", 0.5, 1.0)), busy=True, loaded_works={"w1"}, vcp=1.0)
    assert decision.bid is None and decision.refusal == BUSY


def test_decide_bid__work_not_loaded__refused():
    decision = decide_bid(_cfp(("t1", 0.5, 1.0)), busy=False, loaded_works={"other"}, vcp=1.0)
    assert decision.refusal == NOT_LOADED


def test_decide_bid__no_tasks__refused():
    decision = decide_bid(CallForBids(work_id="w1", tasks=()), busy=False, loaded_works={"w1"},
                          vcp=1.0)
    assert decision.refusal == NO_TASK


def test_decide_bid__own_profile_wins_over_blackboard_and_analyst():
    cfp = _cfp(("t1", 0.5, 8.0), ("t2", 0.4, None), ("t3", 0.3, None))
    decision = decide_bid(cfp, busy=False, loaded_works={"w1"}, vcp=4.0,
                          own_costs={"t1": 2.0}, analyst_costs={"t1": 100.0, "t2": 12.0})
    assert [c.t_est for c in decision.bid.choices] == [0.5, 3.0, None]


def test_task_cost__nonfinite_or_zero_costs__skipped():
    task = OpenTask(task_id="t1", complexity=0.5)
    assert task_cost(task, own_costs={"t1": math.nan}, analyst_costs={"t1": 0.0}) is None
    assert task_cost(task, own_costs={"t1": math.inf}, analyst_costs={"t1": 3.0}) == 3.0


def test_decide_bid__extreme_vcp__estimate_stays_within_ontology():
    decision = decide_bid(_cfp(("t1", 0.5, 1e6)), busy=False, loaded_works={"w1"}, vcp=1e-6)
    assert decision.bid.choices[0].t_est == 1e7
    check(decision.bid)


@pytest.mark.parametrize("baseline, expected", [(1, 1), (2, 1), (16, 1), (64, 1), (256, 5),
                                               (1024, 20)])
def test_profile_spp__two_percent_at_least_one(baseline, expected):
    assert profile_spp(baseline) == expected


def test_profile_spp__bad_baseline__clear_error():
    with pytest.raises(ValueError, match="baseline spp"):
        profile_spp(0)


def test_profiled_cost__fixed_call_cost_not_scaled():
    # 51 of 1024 spp took 0.104 s on a V_cp = 2 machine: 0.1 s of samples + 4 ms of call.
    cost = profiled_cost(0.104, spp=51, baseline_spp=1024, vcp=2.0)
    expected = (CALL_OVERHEAD_S + 0.100 * 1024 / 51) * 2.0
    assert cost == pytest.approx(expected, rel=1e-9)


def test_profiled_cost__tiny_time__overhead_at_most_half():
    cost = profiled_cost(0.002, spp=1, baseline_spp=20, vcp=1.0)
    assert cost == pytest.approx(0.001 + 0.001 * 20)


def test_profiled_cost__full_baseline__equals_measured_time():
    assert profiled_cost(0.5, spp=8, baseline_spp=8, vcp=1.0) == pytest.approx(0.5)


def test_profiled_cost__zero_time__adaptation_error():
    with pytest.raises(AdaptationError):
        profiled_cost(0.0, spp=1, baseline_spp=8, vcp=1.0)
