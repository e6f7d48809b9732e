"""The Blackboard's table, in SQLite (paper, "Blackboard service").

One row per task with the paper's seven fields, IdWork, IdTask, Size, Complexity, T_est, T_real
and Agent, plus the workflow's state (open -> assigned -> done, or back to open on release, or
failed when the work is given up), the number of times the task was assigned, and the finished
task's tile result (so a restarted Master finds finished work and does not render it again).

State table (anything absent is `wrong-state`; `unauthorised` where another agent holds it):

| operation | from | to | who |
|---|---|---|---|
| create-work | (none) | open | the Master (checked by the Blackboard agent) |
| write-estimate | open; assigned | same | anyone while open; the assigned agent while assigned |
| assign | open | assigned (attempts + 1) | the Master |
| write-real | assigned | done | for the agent the task is assigned to (by it, or by the Master naming it) |
| write-real again | done | done (unchanged) | the same agent (an idempotent retry) |
| release | assigned | open (agent cleared) | the Master |
| release, give-up | open; assigned | failed | the Master |

A disk that is full (or read-only) is one `BlackboardError` (`internal-error`, "disk full: ...")
per refused write, never a traceback: the transaction is rolled back and the table stays as it
was, so the Master can stop the work with that reason instead of retrying.

`BlackboardStore` is synchronous: each operation is one short transaction (`BEGIN IMMEDIATE`,
WAL journal, `synchronous=FULL`, so a finished row survives a crash of the process the moment
the call returns). `AsyncBlackboardStore` runs every call on one dedicated worker thread, which
owns the connection, so an agent's event loop never blocks on SQLite.
"""

from __future__ import annotations

import asyncio
import math
import sqlite3
from concurrent.futures import ThreadPoolExecutor
from functools import partial
from pathlib import Path
from typing import Iterable

from magarro.ontology.blackboard import (
    BbAddPass, BbAssign, BbCreateWork, BbErrorReason, BbProgress, BbQuery, BbRelease, BbRow,
    BbRows, BbTask,
    BbWriteEstimate, BbWriteReal, Order, TaskState,
)
from magarro.ontology.rendering import RENDERING, TileResult, pass_row_id, split_row_id

SCHEMA_VERSION = 1
_SCHEMA = """
CREATE TABLE IF NOT EXISTS tasks (
    id_work    TEXT    NOT NULL,
    id_task    TEXT    NOT NULL,
    size       INTEGER NOT NULL CHECK (size > 0),
    complexity REAL    NOT NULL CHECK (complexity >= 0),
    t_est      REAL             CHECK (t_est IS NULL OR t_est > 0),
    t_real     REAL             CHECK (t_real IS NULL OR t_real > 0),
    agent      TEXT,
    state      TEXT    NOT NULL DEFAULT 'open'
                       CHECK (state IN ('open', 'assigned', 'done', 'failed')),
    attempts   INTEGER NOT NULL DEFAULT 0,
    result     TEXT,
    PRIMARY KEY (id_work, id_task)
) WITHOUT ROWID;
CREATE INDEX IF NOT EXISTS tasks_by_state ON tasks (id_work, state, complexity DESC);
"""
_COLUMNS = "id_work, id_task, size, complexity, t_est, t_real, agent, state, attempts, result"


class BlackboardError(Exception):
    def __init__(self, reason: BbErrorReason, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


def _seconds(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value) or value <= 0:
        raise BlackboardError(BbErrorReason.BAD_VALUE, f"{name} must be a positive finite number of seconds, got {value!r}")
    return float(value)


class BlackboardStore:
    """The table in one SQLite file (or ":memory:" for tests that need no restart)."""

    def __init__(self, path: str | Path) -> None:
        self.path = str(path)
        self._db = sqlite3.connect(self.path, isolation_level=None, check_same_thread=False)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=FULL")
        self._db.execute("PRAGMA busy_timeout=5000")
        version = self._db.execute("PRAGMA user_version").fetchone()[0]
        if version not in (0, SCHEMA_VERSION):
            raise BlackboardError(BbErrorReason.INTERNAL_ERROR,
                                  f"{self.path} has schema version {version}, this code knows "
                                  f"{SCHEMA_VERSION}")
        self._db.executescript(_SCHEMA)
        self._db.execute(f"PRAGMA user_version={SCHEMA_VERSION}")

    def close(self) -> None:
        self._db.close()

    # --- reads -------------------------------------------------------------------------------

    def query(self, query: BbQuery) -> BbRows:
        where, args = ["id_work = ?"], [query.id_work]
        if query.id_task is not None:
            where.append("id_task = ?")
            args.append(query.id_task)
        if query.state is not None:
            where.append("state = ?")
            args.append(str(query.state))
        condition = " AND ".join(where)
        order = ("complexity DESC, id_task" if query.order == Order.COMPLEXITY_DESC
                 else "id_task")
        total = self._db.execute(f"SELECT COUNT(*) FROM tasks WHERE {condition}",
                                 args).fetchone()[0]
        limit = -1 if query.limit is None else query.limit
        found = self._db.execute(
            f"SELECT {_COLUMNS} FROM tasks WHERE {condition} ORDER BY {order} LIMIT ? OFFSET ?",
            [*args, limit, query.offset]).fetchall()
        rows = tuple(_row(r, with_result=query.with_results) for r in found)
        end = query.offset + len(rows)
        return BbRows(rows=rows, total=total, next_offset=end if end < total else None)

    def rows(self, id_work: str) -> tuple[BbRow, ...]:
        return self.query(BbQuery(id_work=id_work, with_results=True)).rows

    def row(self, id_work: str, id_task: str) -> BbRow:
        found = self._db.execute(f"SELECT {_COLUMNS} FROM tasks WHERE id_work = ? AND id_task = ?",
                                 (id_work, id_task)).fetchone()
        if found is None:
            known = self._db.execute("SELECT 1 FROM tasks WHERE id_work = ? LIMIT 1",
                                     (id_work,)).fetchone()
            if known is None:
                raise BlackboardError(BbErrorReason.UNKNOWN_WORK, f"no work {id_work}")
            raise BlackboardError(BbErrorReason.UNKNOWN_TASK, f"work {id_work} has no task "
                                                              f"{id_task}")
        return _row(found, with_result=True)

    def progress(self, id_work: str) -> BbProgress:
        """The work's tasks counted by state (all zero for a work not created yet)."""
        counts = {str(state): (0, 0) for state in TaskState}
        for state, count, estimated in self._db.execute(
                "SELECT state, COUNT(*), COUNT(t_est) FROM tasks WHERE id_work = ? "
                "GROUP BY state", (id_work,)):
            counts[state] = (count, estimated)
        return BbProgress(id_work=id_work, total=sum(c for c, _ in counts.values()),
                          estimated=sum(e for _, e in counts.values()),
                          **{str(state): counts[str(state)][0] for state in TaskState})

    def result_blobs(self) -> set[str]:
        """The SHA-256 of every tile a row's result names (the Repository keeps these)."""
        found = set()
        for (text,) in self._db.execute("SELECT result FROM tasks WHERE result IS NOT NULL"):
            result = RENDERING.decode(text)
            if isinstance(result, TileResult):
                found.add(result.tile.sha256)
        return found

    # --- writes ------------------------------------------------------------------------------

    def create_work(self, id_work: str, tasks: Iterable[BbTask]) -> tuple[BbRow, ...]:
        tasks = tuple(tasks)
        ids = [t.id_task for t in tasks]
        if not tasks or len(set(ids)) != len(ids):
            raise BlackboardError(BbErrorReason.BAD_VALUE, f"work {id_work} needs tasks with "
                                                          "distinct ids")
        wanted = {(t.id_task, t.size, float(t.complexity)) for t in tasks}
        with self._transaction():
            have = {(r[0], r[1], r[2]) for r in self._db.execute(
                "SELECT id_task, size, complexity FROM tasks WHERE id_work = ?", (id_work,))
                if split_row_id(r[0])[1] == 0}   # top-up passes are not the work's tasks
            if have and have != wanted:
                raise BlackboardError(BbErrorReason.CONFLICT,
                                      f"work {id_work} exists with other tasks")
            if not have:
                self._db.executemany(
                    "INSERT INTO tasks (id_work, id_task, size, complexity) VALUES (?, ?, ?, ?)",
                    [(id_work, t.id_task, t.size, float(t.complexity)) for t in tasks])
        return self.rows(id_work)

    def add_pass(self, id_work: str, id_task: str, pass_index: int) -> BbRow:
        """A top-up pass of a task: a new open row with the task's size and complexity."""
        if pass_index < 1:
            raise BlackboardError(BbErrorReason.BAD_VALUE, f"pass {pass_index}: top-up passes "
                                                          "count from 1")
        row_id = pass_row_id(id_task, pass_index)
        with self._transaction():
            task = self.row(id_work, id_task)
            exists = self._db.execute("SELECT 1 FROM tasks WHERE id_work = ? AND id_task = ?",
                                      (id_work, row_id)).fetchone()
            if not exists:
                self._db.execute(
                    "INSERT INTO tasks (id_work, id_task, size, complexity) VALUES (?, ?, ?, ?)",
                    (id_work, row_id, task.size, float(task.complexity)))
        return self.row(id_work, row_id)

    def write_estimate(self, id_work: str, id_task: str, *, agent: str, t_est: float) -> BbRow:
        t_est = _seconds("T_est", t_est)
        with self._transaction():
            row = self.row(id_work, id_task)
            if row.state is TaskState.ASSIGNED and row.agent != agent:
                raise BlackboardError(BbErrorReason.UNAUTHORISED,
                                      f"{id_task} is assigned to {row.agent}, not {agent}")
            if row.state not in (TaskState.OPEN, TaskState.ASSIGNED):
                raise BlackboardError(BbErrorReason.WRONG_STATE, f"{id_task} is {row.state}")
            self._update(id_work, id_task, t_est=t_est)
        return self.row(id_work, id_task)

    def assign(self, id_work: str, id_task: str, agent: str) -> BbRow:
        if not agent:
            raise BlackboardError(BbErrorReason.BAD_VALUE, "assign needs the agent's name")
        with self._transaction():
            row = self.row(id_work, id_task)
            if row.state is not TaskState.OPEN:
                raise BlackboardError(BbErrorReason.WRONG_STATE,
                                      f"{id_task} is {row.state}"
                                      + (f" (to {row.agent})" if row.agent else ""))
            self._update(id_work, id_task, agent=agent, state=TaskState.ASSIGNED,
                         attempts=row.attempts + 1)
        return self.row(id_work, id_task)

    def write_real(self, id_work: str, id_task: str, *, agent: str, t_real: float,
                   result: TileResult | None = None) -> BbRow:
        t_real = _seconds("T_real", t_real)
        if result is not None and (result.work_id, result.row_id) != (id_work, id_task):
            raise BlackboardError(BbErrorReason.BAD_VALUE,
                                  f"the result is for {result.work_id}/{result.row_id}, "
                                  f"not {id_work}/{id_task}")
        with self._transaction():
            row = self.row(id_work, id_task)
            if row.state in (TaskState.ASSIGNED, TaskState.DONE) and row.agent != agent:
                raise BlackboardError(BbErrorReason.UNAUTHORISED,
                                      f"{id_task} is assigned to {row.agent}, not {agent}: only "
                                      "the assigned agent may write its T_real")
            if row.state is TaskState.DONE:
                return row  # a retry by the same agent: the first write stands
            if row.state is not TaskState.ASSIGNED:
                raise BlackboardError(BbErrorReason.WRONG_STATE,
                                      f"{id_task} is {row.state}, not assigned to {agent}")
            self._update(id_work, id_task, t_real=t_real, state=TaskState.DONE,
                         result=None if result is None else RENDERING.encode(result))
        return self.row(id_work, id_task)

    def release(self, id_work: str, id_task: str, *, give_up: bool = False) -> BbRow:
        with self._transaction():
            row = self.row(id_work, id_task)
            allowed = (TaskState.OPEN, TaskState.ASSIGNED) if give_up else (TaskState.ASSIGNED,)
            if row.state not in allowed:
                raise BlackboardError(BbErrorReason.WRONG_STATE, f"{id_task} is {row.state}")
            self._update(id_work, id_task, agent=None,
                         state=TaskState.FAILED if give_up else TaskState.OPEN)
        return self.row(id_work, id_task)

    def apply(self, request, sender: str) -> BbRows:
        """Performs one write term of the blackboard ontology on behalf of `sender`."""
        match request:
            case BbCreateWork(id_work=work, tasks=tasks):
                rows = self.create_work(work, tasks)
            case BbAddPass(id_work=work, id_task=task, pass_index=k):
                rows = (self.add_pass(work, task, k),)
            case BbWriteEstimate(id_work=work, id_task=task, t_est=t_est):
                rows = (self.write_estimate(work, task, agent=sender, t_est=t_est),)
            case BbAssign(id_work=work, id_task=task, agent=agent):
                rows = (self.assign(work, task, agent),)
            case BbWriteReal(id_work=work, id_task=task, t_real=t_real, result=result,
                             agent=named):  # `agent`: the Master, for the assignee
                rows = (self.write_real(work, task, agent=named or sender, t_real=t_real,
                                        result=result),)
            case BbRelease(id_work=work, id_task=task, give_up=give_up):
                rows = (self.release(work, task, give_up=give_up),)
            case _:
                raise BlackboardError(BbErrorReason.BAD_VALUE,
                                      f"{type(request).__name__} is not a blackboard write")
        return BbRows(rows=rows, total=len(rows))

    # --- internals ---------------------------------------------------------------------------

    def _transaction(self):
        return _Transaction(self._db, self.path)

    def _update(self, id_work: str, id_task: str, **columns) -> None:
        names = ", ".join(f"{name} = ?" for name in columns)
        values = [str(v) if isinstance(v, TaskState) else v for v in columns.values()]
        self._db.execute(f"UPDATE tasks SET {names} WHERE id_work = ? AND id_task = ?",
                         [*values, id_work, id_task])


class _Transaction:
    """BEGIN IMMEDIATE ... COMMIT, or ROLLBACK on an exception; nested use joins the outer one."""

    def __init__(self, db: sqlite3.Connection, path: str) -> None:
        self._db = db
        self._path = path
        self._outer = False

    def __enter__(self):
        if not self._db.in_transaction:
            try:
                self._db.execute("BEGIN IMMEDIATE")
            except sqlite3.OperationalError as error:
                raise _storage_error(error, self._path) from None
            self._outer = True
        return self

    def __exit__(self, kind, value, traceback) -> None:
        if not self._outer:
            return
        try:
            self._db.execute("ROLLBACK" if kind else "COMMIT")
        except sqlite3.OperationalError as error:
            if self._db.in_transaction:
                self._db.execute("ROLLBACK")
            raise _storage_error(error, self._path) from None
        if isinstance(value, sqlite3.OperationalError):
            raise _storage_error(value, self._path) from None


_FULL = {sqlite3.SQLITE_FULL, sqlite3.SQLITE_IOERR, sqlite3.SQLITE_READONLY}


def _storage_error(error: sqlite3.OperationalError, path: str) -> Exception:
    """A write the disk refused, as a BlackboardError; other SQLite errors unchanged."""
    code = getattr(error, "sqlite_errorcode", None)
    if code is not None and (code & 0xFF) in _FULL:
        what = "disk full" if code & 0xFF == sqlite3.SQLITE_FULL else "cannot write"
        return BlackboardError(BbErrorReason.INTERNAL_ERROR,
                               f"{what}: the Blackboard cannot write {path} ({error})")
    return error


def _row(r: tuple, *, with_result: bool) -> BbRow:
    result = RENDERING.decode(r[9]) if with_result and r[9] is not None else None
    return BbRow(id_work=r[0], id_task=r[1], size=r[2], complexity=r[3], t_est=r[4],
                 t_real=r[5], agent=r[6], state=TaskState(r[7]), attempts=r[8], result=result)


class AsyncBlackboardStore:
    """The same operations as coroutines, each run on one dedicated thread that owns the
    SQLite connection (so calls are serialised and the event loop never blocks)."""

    def __init__(self, store: BlackboardStore) -> None:
        self._store = store
        self._thread = ThreadPoolExecutor(max_workers=1, thread_name_prefix="blackboard-db")

    @classmethod
    async def open(cls, path: str | Path) -> AsyncBlackboardStore:
        thread = ThreadPoolExecutor(max_workers=1, thread_name_prefix="blackboard-db")
        store = await asyncio.get_running_loop().run_in_executor(thread, BlackboardStore, path)
        self = cls.__new__(cls)
        self._store, self._thread = store, thread
        return self

    async def _call(self, method, *args, **kwargs):
        return await asyncio.get_running_loop().run_in_executor(
            self._thread, partial(method, *args, **kwargs))

    async def query(self, query: BbQuery) -> BbRows:
        return await self._call(self._store.query, query)

    async def rows(self, id_work: str) -> tuple[BbRow, ...]:
        return await self._call(self._store.rows, id_work)

    async def progress(self, id_work: str) -> BbProgress:
        return await self._call(self._store.progress, id_work)

    async def result_blobs(self) -> set[str]:
        return await self._call(self._store.result_blobs)

    async def row(self, id_work: str, id_task: str) -> BbRow:
        return await self._call(self._store.row, id_work, id_task)

    async def apply(self, request, sender: str) -> BbRows:
        return await self._call(self._store.apply, request, sender)

    async def create_work(self, id_work: str, tasks: Iterable[BbTask]) -> tuple[BbRow, ...]:
        return await self._call(self._store.create_work, id_work, tuple(tasks))

    async def write_estimate(self, id_work: str, id_task: str, *, agent: str,
                             t_est: float) -> BbRow:
        return await self._call(self._store.write_estimate, id_work, id_task, agent=agent,
                                t_est=t_est)

    async def assign(self, id_work: str, id_task: str, agent: str) -> BbRow:
        return await self._call(self._store.assign, id_work, id_task, agent)

    async def write_real(self, id_work: str, id_task: str, *, agent: str, t_real: float,
                         result: TileResult | None = None) -> BbRow:
        return await self._call(self._store.write_real, id_work, id_task, agent=agent,
                                t_real=t_real, result=result)

    async def release(self, id_work: str, id_task: str, *, give_up: bool = False) -> BbRow:
        return await self._call(self._store.release, id_work, id_task, give_up=give_up)

    async def close(self) -> None:
        await self._call(self._store.close)
        self._thread.shutdown(wait=True)
