"""The progress line of `magarro render` on stderr: this process's phases, then the work's.

A work's Blackboard keeps one row per pass: a task's own row, and `TASK:pK` for its top-up pass
k (`magarro.ontology.rendering.pass_row_id`). The line counts the tasks (first passes) and the
top-up passes apart, `12/16 tasks + 3/5 top-up passes`: counted together, a work of 16 tasks
read 16/21 once 5 passes were added, and its bar moved back."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass

from magarro.ontology.blackboard import TaskState
from magarro.ontology.rendering import split_row_id


@dataclass(frozen=True)
class PassCounts:
    """A work's rows split into its tasks (first passes) and top-up passes, each done/all."""

    tasks_done: int
    tasks: int
    passes_done: int = 0
    passes: int = 0

    @property
    def rows(self) -> int:
        return self.tasks + self.passes

    @property
    def done(self) -> int:
        return self.tasks_done + self.passes_done


def pass_counts(rows) -> PassCounts:
    """`rows`: the work's Blackboard rows (`BbRow`: `id_task`, `state`)."""
    tasks = [split_row_id(r.id_task)[1] == 0 for r in rows]
    done = [r.state is TaskState.DONE for r in rows]
    return PassCounts(tasks_done=sum(t and d for t, d in zip(tasks, done)), tasks=sum(tasks),
                      passes_done=sum(d and not t for t, d in zip(tasks, done)),
                      passes=len(tasks) - sum(tasks))


class ProgressLine:
    """The progress line on stderr: each phase with its elapsed time, rewritten in place on a
    terminal; elsewhere (a log, a pipe) one line per phase, so that logs stay readable."""

    def __init__(self, started: float, stream=None) -> None:
        self.started, self.stream = started, stream or sys.stderr
        self.tty = self.stream.isatty()
        self.last: str | None = None
        self.open = False           # a line is on the terminal without its newline

    def phase(self, name: str) -> None:
        """A phase of this process (before the work reaches the Master)."""
        self._show(name, f"{name:<20} {time.perf_counter() - self.started:6.1f}s")

    def work(self, status) -> None:
        """`status`: a `magarro.agents.client.Progress`."""
        self._show(status.phase, progress_text(status, time.perf_counter() - self.started))

    def end(self) -> None:
        if self.open:
            print(file=self.stream, flush=True)
            self.open = False

    def _show(self, key: str, text: str) -> None:
        if self.tty:
            print("\r" + text.ljust(79), end="", file=self.stream, flush=True)
            self.open = True
        elif key != self.last:
            print(text, file=self.stream, flush=True)
        self.last = key


def stale_split(split: PassCounts | None, progress) -> bool:
    """Whether the rows must be read again to split `progress` (a `BbProgress`: counts of all
    rows) into tasks and passes: none read yet, rows added since, or a pass done since. With no
    pass, the counts alone say it all (a work's tasks are created at once)."""
    return progress.total > 0 and (split is None or split.rows != progress.total
                                   or (split.passes > 0 and split.done != progress.done))


def shown_counts(split: PassCounts | None, progress) -> PassCounts:
    """What the line shows: the counts of `progress` when there is no pass; else the last
    split, rows added since counted as passes (tasks are all created at once) and what was
    done since shown at the next read (at most a `CLOCK_S` later)."""
    if split is None:
        return PassCounts(tasks_done=progress.done, tasks=progress.total)
    if split.passes == 0 and split.rows == progress.total:
        return PassCounts(tasks_done=progress.done, tasks=progress.total)
    return PassCounts(tasks_done=split.tasks_done, tasks=split.tasks,
                      passes_done=split.passes_done,
                      passes=max(split.passes, progress.total - split.tasks))


def progress_text(status, wall: float) -> str:
    """One line: the phase and its elapsed time, the tasks done (and the top-up passes, when
    there are any), the wall time, an ETA once tiles come back (`status` is a
    `magarro.agents.client.Progress`: `done`/`total` count tasks, `passes_done`/`passes` the
    top-up passes)."""
    width = 20
    done, total = status.done, status.total
    filled = int(width * done / total) if total else 0
    passes, passes_done = status.passes, status.passes_done
    rows, rows_done = total + passes, done + passes_done     # the ETA: every pass left
    eta = f"ETA {status.phase_elapsed * (rows - rows_done) / rows_done:4.0f}s" \
        if rows_done and status.phase == "rendering" else ""
    if getattr(status, "waiting_for", ""):
        return (f"{status.phase:<10} {status.phase_elapsed:5.1f}s: {status.waiting_for}  "
                f"wall {wall:5.1f}s")
    topped = f" + {passes_done}/{passes} top-up passes" if passes else ""
    return (f"{status.phase:<10} {status.phase_elapsed:5.1f}s [{'#' * filled}{'.' * (width - filled)}]"
            f" {done}/{total} tasks{topped}  wall {wall:5.1f}s  {eta}").rstrip()
