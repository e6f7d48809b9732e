"""The queue policy without SPADE: control actions, which frames start, how agents are shared."""

import pytest

from magarro.agents.work_queue import (
    MAX_ACTIVE_RUNS, Candidate, Demand, control, frames_to_start, share_agents, work_state_of,
)
from magarro.ontology.farm import Action, WorkState, parse_frames

S = WorkState


@pytest.mark.parametrize("state, action, target", [
    (S.QUEUED, Action.CANCEL, S.CANCELLED), (S.RUNNING, Action.CANCEL, S.CANCELLED),
    (S.RUNNING, Action.PAUSE, S.PAUSED), (S.PAUSED, Action.RESUME, S.QUEUED),
    (S.FAILED, Action.RETRY, S.QUEUED), (S.CANCELLED, Action.RETRY, S.QUEUED),
])
def test_control_actions_allowed_by_the_state(state, action, target):
    assert control(state, action) is target


@pytest.mark.parametrize("state, action", [
    (S.DONE, Action.CANCEL), (S.RUNNING, Action.RESUME), (S.QUEUED, Action.RETRY),
    (S.CANCELLED, Action.PAUSE), (S.FAILED, Action.RESUME),
])
def test_control_refused_names_the_state_and_what_is_allowed(state, action):
    with pytest.raises(ValueError, match=f"cannot {action.value} a work that is {state.value}"):
        control(state, action)


def test_higher_priority_frames_start_first_then_submission_then_frame_order():
    waiting = [Candidate("low", 0, 0, 1, S.QUEUED),
               Candidate("frames", 1, 5, 3, S.QUEUED), Candidate("frames", 0, 5, 3, S.QUEUED),
               Candidate("high", 0, 9, 2, S.QUEUED), Candidate("paused", 0, 99, 0, S.PAUSED)]
    started = frames_to_start(waiting, active=0, limit=3)
    assert [(c.work_id, c.frame_index) for c in started] == [
        ("high", 0), ("frames", 0), ("frames", 1)]
    assert frames_to_start(waiting, active=MAX_ACTIVE_RUNS) == []


def test_free_agents_go_to_the_highest_priority_run_up_to_its_open_tasks():
    demands = [Demand("low", 0, 1, 0, open_tasks=8), Demand("high", 9, 2, 0, open_tasks=1),
               Demand("paused", 99, 0, 0, open_tasks=5, paused=True)]
    shares = share_agents(demands, {"a3", "a1", "a2"})
    assert shares == {"high": ["a1"], "low": ["a2", "a3"]}


def test_an_agent_not_eligible_for_the_top_run_goes_to_the_next():
    demands = [Demand("top", 9, 1, 0, open_tasks=4, eligible=frozenset({"gpu"})),
               Demand("next", 0, 2, 0, open_tasks=4)]
    assert share_agents(demands, ["cpu", "gpu"]) == {"top": ["gpu"], "next": ["cpu"]}


def test_a_run_without_open_tasks_takes_no_agent():
    assert share_agents([Demand("w", 0, 0, 0, open_tasks=0)], ["a"]) == {}


def test_work_state_follows_its_frames():
    assert work_state_of(["done", "done"], S.RUNNING) is S.DONE
    assert work_state_of(["done", "running"], S.RUNNING) is S.RUNNING
    assert work_state_of(["done", "failed"], S.RUNNING) is S.FAILED
    assert work_state_of(["done", "cancelled"], S.CANCELLED) is S.CANCELLED


@pytest.mark.parametrize("text, frames", [
    ("1-3", [1, 2, 3]), ("1-48:16", [1, 17, 33]), ("7", [7]), ("0-0", [0])])
def test_frame_ranges_parse(text, frames):
    assert parse_frames(text).frames() == frames


@pytest.mark.parametrize("text", ["3-1", "a-b", "1-4:0", "1-20000000"])
def test_bad_frame_ranges_are_refused_with_the_form_expected(text):
    with pytest.raises(ValueError, match="--frames"):
        parse_frames(text)
