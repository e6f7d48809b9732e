"""The Master's queue, kept in SQLite (`queue.sqlite3` in the farm's state folder).

One row per work: its submission (the `submit-work` term as the Master received it), priority,
submission order, state, times and the state of each frame (with the blob refs of the frames
written). A Master started on the same state folder reads it back and resumes: works that were
running are queued again and their unfinished frames wait again (the Blackboard keeps the
tiles already rendered, so resuming renders nothing twice).

Writes are small and rare (a state change, a frame finished): they run on the caller's thread,
each in its own transaction, so a crash loses at most the change being written.
"""

from __future__ import annotations

import sqlite3
import time
from dataclasses import dataclass
from pathlib import Path

import msgspec

from magarro.ontology.farm import FARM, FrameState, FrameStatus, SubmitWork, WorkState

SCHEMA = """
CREATE TABLE IF NOT EXISTS works (
    work_id TEXT PRIMARY KEY,
    seq INTEGER NOT NULL,
    priority INTEGER NOT NULL,
    state TEXT NOT NULL,
    submit TEXT NOT NULL,
    submitted_at REAL NOT NULL,
    started_at REAL NOT NULL DEFAULT 0,
    finished_at REAL NOT NULL DEFAULT 0,
    reason TEXT NOT NULL DEFAULT '',
    frames TEXT NOT NULL
)
"""

_FRAMES = msgspec.json.Decoder(tuple[FrameStatus, ...])
_ENCODER = msgspec.json.Encoder()


@dataclass
class QueuedWork:
    """A work of the queue as the Master holds it (mutable; `QueueStore.save` persists it)."""

    work_id: str
    seq: int
    priority: int
    state: WorkState
    submit: SubmitWork
    submitted_at: float
    frames: list[FrameStatus]
    started_at: float = 0.0
    finished_at: float = 0.0
    reason: str = ""

    @property
    def frame_numbers(self) -> list[int]:
        return [f.frame for f in self.frames]


class QueueStore:
    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(self.path, isolation_level=None)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute(SCHEMA)

    def close(self) -> None:
        self._db.close()

    def next_seq(self) -> int:
        (value,) = self._db.execute("SELECT COALESCE(MAX(seq), 0) + 1 FROM works").fetchone()
        return int(value)

    def save(self, work: QueuedWork) -> None:
        frames = _ENCODER.encode(tuple(work.frames)).decode()
        with self._db:
            self._db.execute(
                "INSERT INTO works (work_id, seq, priority, state, submit, submitted_at, "
                "started_at, finished_at, reason, frames) VALUES (?,?,?,?,?,?,?,?,?,?) "
                "ON CONFLICT(work_id) DO UPDATE SET seq=excluded.seq, "
                "priority=excluded.priority, state=excluded.state, submit=excluded.submit, "
                "started_at=excluded.started_at, finished_at=excluded.finished_at, "
                "reason=excluded.reason, frames=excluded.frames",
                (work.work_id, work.seq, work.priority, work.state.value,
                 FARM.encode(work.submit), work.submitted_at, work.started_at,
                 work.finished_at, work.reason, frames))

    def load(self) -> list[QueuedWork]:
        """Every work, in submission order; running ones (the Master stopped) queued again."""
        works = []
        for row in self._db.execute(
                "SELECT work_id, seq, priority, state, submit, submitted_at, started_at, "
                "finished_at, reason, frames FROM works ORDER BY seq"):
            work_id, seq, priority, state, submit, submitted, started, finished, reason, \
                frames = row
            submission = FARM.decode(submit)
            if not isinstance(submission, SubmitWork):
                continue
            work = QueuedWork(work_id=work_id, seq=seq, priority=priority,
                              state=WorkState(state), submit=submission,
                              submitted_at=submitted, started_at=started, finished_at=finished,
                              reason=reason, frames=list(_FRAMES.decode(frames)))
            if work.state is WorkState.RUNNING:
                work.state = WorkState.QUEUED
            work.frames = [msgspec.structs.replace(f, state=FrameState.WAITING)
                           if f.state is FrameState.RUNNING else f for f in work.frames]
            works.append(work)
        return works


def new_work(submit: SubmitWork, *, seq: int, now: float | None = None) -> QueuedWork:
    """A queued work of `submit`: one waiting frame per frame of its range (frame 0 alone
    without a range)."""
    frames = submit.frames.frames() if submit.frames is not None else [0]
    return QueuedWork(work_id=submit.request.work_id, seq=seq, priority=submit.priority,
                      state=WorkState.QUEUED, submit=submit,
                      submitted_at=time.time() if now is None else now,
                      frames=[FrameStatus(frame=f) for f in frames])
