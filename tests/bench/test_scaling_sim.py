"""The discrete-event schedule simulator of bench/scaling_sim.py: known schedules by hand."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from scaling_sim import Overheads, SimAgent, SimTask, SimulationError, simulate


def tasks_of(*costs, estimates=None):
    estimates = estimates or costs
    return [SimTask(id=str(i), cost=c, estimate=e) for i, (c, e) in enumerate(zip(costs, estimates))]


def agents(n, **kw):
    return [SimAgent(name=f"a{i}", **kw) for i in range(n)]


def test_simulate__largest_first__lpt_schedule():
    # [3,3,2,2,2] on 2 agents, largest first: a gets 3,2,2 and b gets 3,2 -> makespan 7, ideal 6
    s = simulate(tasks_of(3, 3, 2, 2, 2), agents(2))
    assert s.makespan == pytest.approx(7.0)
    assert s.ideal == pytest.approx(6.0)
    assert s.ratio == pytest.approx(7 / 6)


def test_simulate__fifo__order_kept_and_worse_than_largest_first():
    # small tiles first, the big one last: pulled in order it ends alone
    s = simulate(tasks_of(1, 1, 1, 1, 4), agents(2), policy="fifo")
    assert s.makespan == pytest.approx(6.0)
    assert simulate(tasks_of(1, 1, 1, 1, 4), agents(2)).makespan == pytest.approx(4.0)


def test_simulate__overheads__added_per_task():
    s = simulate(tasks_of(1, 1), agents(1), overheads=Overheads(dispatch_s=0.1, report_s=0.2))
    assert s.makespan == pytest.approx(2 * 1.3)


def test_simulate__heterogeneous_speeds__fast_agent_does_more():
    s = simulate(tasks_of(*[1.0] * 10), [SimAgent(name="slow", speed=1), SimAgent(name="fast", speed=4)])
    done = {name: sum(1 for a in s.assignments if a.agent == name) for name in ("slow", "fast")}
    assert done["fast"] > done["slow"]
    assert s.ideal == pytest.approx(10 / 5)
    assert s.makespan >= s.ideal


def test_simulate__agent_fails_mid_task__task_retried_after_detection():
    # b fails at 1 holding a 3 s task; it returns at 1.5 and a (busy until 3) takes it
    s = simulate(tasks_of(3, 3, 2, 2, 2), [SimAgent(name="a"), SimAgent(name="b", fails_at=1.0)],
                 overheads=Overheads(detect_s=0.5))
    assert s.failed_agents == ("b",)
    assert s.retried == 1
    assert s.makespan == pytest.approx(12.0)
    assert sum(1 for a in s.assignments if a.completed) == 5


def test_simulate__every_agent_fails__clear_error():
    with pytest.raises(SimulationError, match="every agent failed"):
        simulate(tasks_of(5, 5), [SimAgent(name="a", fails_at=1.0)])


def test_simulate__idle_agent_waits_for_returned_task():
    # b (faster, served first) takes the 5 s task and fails at 2; a finished its 1 s task and
    # is idle (pool empty) when the task comes back at 3: a must pick it up, not stop -> 3 + 5
    s = simulate(tasks_of(1, 5), [SimAgent(name="a"), SimAgent(name="b", speed=2.0, fails_at=2.0)],
                 overheads=Overheads(detect_s=1.0))
    assert s.makespan == pytest.approx(3.0 + 5.0)


@pytest.mark.parametrize("bad", [
    dict(tasks=tasks_of(1), agents=[]),
    dict(tasks=tasks_of(1), agents=agents(1), policy="random"),
    dict(tasks=tasks_of(1), agents=[SimAgent(name="a"), SimAgent(name="a")]),
])
def test_simulate__bad_input__value_error(bad):
    with pytest.raises(ValueError):
        simulate(**bad)


@pytest.mark.parametrize("make", [
    lambda: SimTask(id="t", cost=math.nan, estimate=1),
    lambda: SimTask(id="t", cost=-1, estimate=1),
    lambda: SimAgent(name="a", speed=0),
    lambda: SimAgent(name="a", speed=math.inf),
    lambda: Overheads(dispatch_s=-0.1),
])
def test_values__nan_negative_or_zero__value_error(make):
    with pytest.raises(ValueError):
        make()


@settings(max_examples=60, deadline=None)
@given(costs=st.lists(st.floats(min_value=0.0, max_value=100.0), min_size=1, max_size=40),
       n=st.integers(min_value=1, max_value=9),
       policy=st.sampled_from(["largest-first", "fifo"]))
def test_simulate__any_work__every_task_once_and_bounds_hold(costs, n, policy):
    s = simulate(tasks_of(*costs), agents(n), policy=policy)
    assert sorted(int(a.task) for a in s.assignments) == list(range(len(costs)))
    assert s.makespan >= max(costs) - 1e-9
    assert s.makespan >= s.ideal - 1e-9
    # list scheduling bound (Graham): makespan <= ideal + longest task
    assert s.makespan <= s.ideal + max(costs) + 1e-9
    for a in agents(n):
        mine = sorted((x.start, x.end) for x in s.assignments if x.agent == a.name)
        assert all(e0 <= s1 + 1e-9 for (_, e0), (s1, _) in zip(mine, mine[1:]))
