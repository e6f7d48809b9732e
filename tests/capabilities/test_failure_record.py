"""The farm's failure record: cut off from a work at 3 failed tasks, isolated after cut-offs
from 2 works within an hour, for 30 minutes, remembered across restarts (its JSON file)."""

from __future__ import annotations

import pytest

from magarro.agents.failure_record import (
    FILE_NAME, ISOLATE_WINDOW_S, ISOLATION_S, FailureRecord, FailureState, record_failure,
)

T0 = 1_800_000_000.0


def fail(state, agent, work, times, start=T0):
    decided = []
    for i in range(times):
        state, line = record_failure(state, agent, work, start + i)
        decided.append(line)
    return state, decided


def test_record__two_failed_tasks__still_offered():
    state, decided = fail(FailureState(), "a", "w1", 2)
    assert state.cut_off("w1") == frozenset() and decided == [None, None]


def test_record__third_failed_task_of_a_work__cut_off_from_it_only():
    # a fails t1, t2, t3 of w1 -> not offered w1 again; w2 still offered; not isolated
    state, decided = fail(FailureState(), "a", "w1", 3)
    assert state.cut_off("w1") == {"a"} and state.cut_off("w2") == frozenset()
    assert decided[2] == "a failed 3 tasks of work w1: not offered its tasks again"
    assert state.isolated(T0 + 10) == {}
    state, again = record_failure(state, "a", "w1", T0 + 20)   # a late failure: nothing new
    assert again is None and state.failures("a") == 4


def test_record__failures_spread_over_works__no_cut_off():
    state = FailureState()
    for n in range(6):
        state, _ = record_failure(state, "a", f"w{n}", T0 + n)
    assert all(state.cut_off(f"w{n}") == frozenset() for n in range(6))
    assert state.isolated(T0 + 10) == {}


def test_record__cut_off_from_two_works_within_the_window__isolated_for_the_stated_time():
    state, _ = fail(FailureState(), "a", "w1", 3)
    state, decided = fail(state, "a", "w2", 3, start=T0 + ISOLATE_WINDOW_S - 10)
    now = T0 + ISOLATE_WINDOW_S - 8
    assert "isolated from the farm for 30 min" in decided[2] and "w1, w2" in decided[2]
    assert state.isolated(now) == {"a": pytest.approx(now + ISOLATION_S)}
    assert state.isolated(now + ISOLATION_S + 1) == {}             # it ends by itself


def test_record__cut_offs_further_apart_than_the_window__not_isolated():
    state, _ = fail(FailureState(), "a", "w1", 3)
    state, decided = fail(state, "a", "w2", 3, start=T0 + ISOLATE_WINDOW_S + 10)
    assert state.isolated(T0 + ISOLATE_WINDOW_S + 13) == {}
    assert decided[2].startswith("a failed 3 tasks of work w2")


def test_record__other_agents_unaffected():
    state, _ = fail(FailureState(), "a", "w1", 3)
    state, _ = fail(state, "a", "w2", 3)
    state, _ = fail(state, "b", "w1", 1)
    assert state.cut_off("w1") == {"a"} and set(state.isolated(T0 + 5)) == {"a"}


def test_failure_record__restarted__still_isolates_and_cuts_off(tmp_path):
    # serve runs: a is cut off from w1 and w2 -> isolated; serve restarts: still isolated
    record = FailureRecord(tmp_path)
    for work in ("w1", "w2"):
        for i in range(3):
            record.task_failed("a@h", work, now=T0 + i)
    record.save()
    again = FailureRecord(tmp_path)
    assert again.cut_off("w1") == {"a@h"} and again.cut_off("w3") == frozenset()
    assert again.isolated(now=T0 + 10) == {"a@h": T0 + 2 + ISOLATION_S}
    assert again.state == record.state


def test_failure_record__unreadable_file__named_not_forgotten(tmp_path):
    (tmp_path / FILE_NAME).write_text("{not json")
    with pytest.raises(ValueError, match=f"{FILE_NAME}: not a failure record"):
        FailureRecord(tmp_path)


def test_record__without_agent_or_work__refused():
    with pytest.raises(ValueError):
        record_failure(FailureState(), "", "w1", T0)
