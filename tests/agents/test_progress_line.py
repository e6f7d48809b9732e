"""The progress line counts a work's tasks and its top-up passes apart (Blackboard rows `TASK`
and `TASK:pK`): pure, over real `BbRow`s and `BbProgress` counts."""

from __future__ import annotations

from magarro.agents.client import Progress
from magarro.agents.progress_line import PassCounts, pass_counts, progress_text, shown_counts, \
    stale_split
from magarro.ontology.blackboard import BbProgress, BbRow, TaskState


def _row(row_id, state=TaskState.OPEN):
    return BbRow(id_work="w", id_task=row_id, size=64, complexity=0.5, state=state)


ROWS = (_row("t1", TaskState.DONE), _row("t2", TaskState.ASSIGNED), _row("t3", TaskState.DONE),
        _row("t1:p1", TaskState.DONE), _row("t3:p1"), _row("t3:p2", TaskState.ASSIGNED),
        _row("a:b:p"))   # a task id may hold ':p' without being a pass


def test_pass_counts__tasks_and_top_up_rows__counted_apart():
    assert pass_counts(ROWS) == PassCounts(tasks_done=2, tasks=4, passes_done=1, passes=3)
    assert pass_counts(()) == PassCounts(tasks_done=0, tasks=0)


def test_progress_text__top_up_passes__tasks_bar_and_passes_beside():
    # 2 of 4 tasks and 1 of 3 passes done after 6 s of rendering: the bar and count are the
    # tasks'; the ETA counts every pass left (4 of 7 rows left, 3 done in 6 s: 8 s)
    line = progress_text(Progress(phase="rendering", done=2, total=4, elapsed=9.0,
                                  phase_elapsed=6.0, passes_done=1, passes=3), wall=10.0)
    assert "[##########..........] 2/4 tasks + 1/3 top-up passes" in line
    assert "ETA    8s" in line


def test_progress_text__no_top_up__no_passes_shown():
    line = progress_text(Progress(phase="rendering", done=3, total=4, elapsed=9.0,
                                  phase_elapsed=6.0), wall=10.0)
    assert "3/4 tasks  wall" in line and "pass" not in line


def test_stale_split__rows_added_or_a_pass_done__read_again():
    no_pass = PassCounts(tasks_done=1, tasks=4)
    with_pass = PassCounts(tasks_done=2, tasks=4, passes_done=0, passes=2)
    assert not stale_split(None, BbProgress(id_work="w"))          # nothing created yet
    assert stale_split(None, BbProgress(id_work="w", total=4))     # never read
    assert not stale_split(no_pass, BbProgress(id_work="w", total=4, done=3))   # tasks only
    assert stale_split(no_pass, BbProgress(id_work="w", total=6, done=1))       # passes added
    assert not stale_split(with_pass, BbProgress(id_work="w", total=6, done=2))
    assert stale_split(with_pass, BbProgress(id_work="w", total=6, done=3))     # one finished


def test_shown_counts__between_reads__new_rows_are_passes_never_tasks():
    # 16 tasks, 10 done, read; then 5 passes added (21 rows): 10/16 tasks + 0/5 passes, not
    # 10/21 tasks (the bar moving back)
    read = PassCounts(tasks_done=10, tasks=16)
    assert shown_counts(read, BbProgress(id_work="w", total=16, done=12)) == PassCounts(
        tasks_done=12, tasks=16)
    assert shown_counts(read, BbProgress(id_work="w", total=21, done=10)) == PassCounts(
        tasks_done=10, tasks=16, passes_done=0, passes=5)
    assert shown_counts(None, BbProgress(id_work="w", total=16, done=3)) == PassCounts(
        tasks_done=3, tasks=16)
