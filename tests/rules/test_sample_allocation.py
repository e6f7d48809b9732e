"""Rules `samples`: samples per task ~ sqrt(V/C) for a time budget or a target error. Pure."""

import math
import random

import pytest

from magarro.rules.sample_allocation import (
    LEVEL_BUDGET, MAX_FACTOR, TaskFigures, allocate, estimated_error, level_budget, remaining_cost,
)


def _task(i, *, variance=1.0, cost=1e-6, pixels=1000, done=0):
    return TaskFigures(task_id=str(i), pixels=pixels, variance=variance, cost=cost, done_spp=done)


def test_allocate__equal_tasks__equal_samples_within_budget():
    tasks = [_task(i) for i in range(4)]
    budget = sum(t.pixels * t.cost for t in tasks) * 100     # 100 spp everywhere
    plan = allocate(tasks, baseline_spp=100, budget_seconds=budget)
    assert set(plan.spp.values()) == {100}
    assert plan.seconds <= budget * 1.001 and plan.estimated_error == pytest.approx(0.01)


def test_allocate__four_times_the_variance__twice_the_samples():
    # n ~ sqrt(V / C): V x4 -> n x2; C x4 -> n /2
    tasks = [_task("a"), _task("b", variance=4.0), _task("c", cost=4e-6)]
    plan = allocate(tasks, baseline_spp=64, budget_seconds=1.0)
    assert plan.spp["b"] == pytest.approx(2 * plan.spp["a"], rel=0.02)
    assert plan.spp["c"] == pytest.approx(plan.spp["a"] / 2, rel=0.02)


def test_allocate__random_tasks__never_worse_than_uniform_at_equal_cost():
    rng = random.Random(5)
    for _ in range(50):
        tasks = [_task(i, variance=rng.lognormvariate(0, 1.5), cost=rng.lognormvariate(-14, 0.7),
                       pixels=rng.randint(100, 5000)) for i in range(12)]
        budget = sum(t.pixels * t.cost for t in tasks) * 64
        plan = allocate(tasks, baseline_spp=64, budget_seconds=budget)
        assert plan.estimated_error <= plan.uniform_error * 1.01
        assert plan.seconds <= budget * 1.02


def test_allocate__by_variance_alone__loses_to_sqrt_v_over_c():
    # the case measured (docs/measured-facts.md#sample-allocation): expensive pixels are also
    # the noisy ones
    tasks = [_task("cheap", variance=1.0, cost=1e-7), _task("dear", variance=4.0, cost=1e-5)]
    budget = 1000 * (1e-7 + 1e-5) * 64
    plan = allocate(tasks, baseline_spp=64, budget_seconds=budget)
    by_variance = {"cheap": None, "dear": None}
    share = budget / (1000 * (1e-7 * 1.0 + 1e-5 * 4.0))       # n ~ V
    by_variance = {"cheap": share * 1.0, "dear": share * 4.0}
    assert remaining_cost(tasks, by_variance) == pytest.approx(budget)
    assert plan.estimated_error < estimated_error(tasks, by_variance)


def test_allocate__target_error__reached_with_the_least_cost():
    tasks = [_task(i, variance=v) for i, v in enumerate((0.5, 1.0, 3.0))]
    plan = allocate(tasks, baseline_spp=64, target_error=0.002)
    assert plan.estimated_error <= 0.002 * 1.01
    fewer = {k: v * 0.95 for k, v in plan.spp.items()}
    assert estimated_error(tasks, fewer) > 0.002


def test_allocate__budget_and_target__the_one_that_stops_first():
    tasks = [_task(i) for i in range(3)]
    tight = allocate(tasks, baseline_spp=64, budget_seconds=3000 * 1e-6 * 10, target_error=1e-6)
    assert set(tight.spp.values()) == {10}                    # the budget stops it
    loose = allocate(tasks, baseline_spp=64, budget_seconds=1e6, target_error=0.1)
    assert set(loose.spp.values()) == {10}                    # the target stops it


def test_allocate__pilot_done__never_fewer_than_pilot_plus_one_nor_above_cap():
    tasks = [_task("quiet", variance=1e-9, done=4), _task("loud", variance=1e9, done=4)]
    # loud reaches the cap (124 more samples of 1000 pixels, 0.124 s); quiet keeps its minimum
    plan = allocate(tasks, baseline_spp=8, budget_seconds=0.1245)
    assert plan.spp["quiet"] == 5 and plan.spp["loud"] == MAX_FACTOR * 8
    spare = allocate(tasks, baseline_spp=8, budget_seconds=10.0)   # more than all caps cost
    assert set(spare.spp.values()) == {MAX_FACTOR * 8}
    nothing = allocate(tasks, baseline_spp=8, budget_seconds=0.0)
    assert set(nothing.spp.values()) == {5}


def test_allocate__all_variances_zero__uniform():
    tasks = [_task(i, variance=0.0, cost=c) for i, c in enumerate((1e-6, 3e-6))]
    plan = allocate(tasks, baseline_spp=64, budget_seconds=1000 * 4e-6 * 32)
    assert plan.spp["0"] == plan.spp["1"] == 32


@pytest.mark.parametrize("kwargs, message", [
    ({}, "budget, a target"),
    ({"budget_seconds": -1.0}, "budget"),
    ({"budget_seconds": math.inf}, "budget"),
    ({"target_error": 0.0}, "target"),
])
def test_allocate__bad_request__clear_error(kwargs, message):
    with pytest.raises(ValueError, match=message):
        allocate([_task(0)], baseline_spp=8, **kwargs)


def test_task_figures__nan_or_negative__refused():
    with pytest.raises(ValueError, match="variance"):
        _task(0, variance=math.nan)
    with pytest.raises(ValueError, match="cost"):
        _task(0, cost=-1.0)


def test_level_budget__levels__shrink_from_vs_to_vb_pilot_taken_off():
    tasks = [_task(i, done=2) for i in range(2)]
    budgets = [level_budget(level, tasks, 100) for level in ("VS", "S", "N", "B", "VB")]
    assert budgets == sorted(budgets, reverse=True)
    assert budgets[0] == pytest.approx(2 * 1000 * 1e-6 * (100 * LEVEL_BUDGET["VS"] - 2))
    with pytest.raises(ValueError, match="level"):
        level_budget("XX", tasks, 100)
