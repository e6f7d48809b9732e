"""The `magarro-blackboard` ontology: reads and writes of the shared Blackboard (paper, "Blackboard
service").

A Blackboard row holds the paper's seven fields, IdWork, IdTask, Size, Complexity, T_est, T_real
and Agent, plus what the workflow needs: the task's state (open, assigned, done, failed), how
many times it was assigned, and the tile result of a finished task (so a restarted Master finds
finished work and composes it without rendering it again). Schema and examples:
docs/ontology-blackboard.md.

| conversation | performative: term |
|---|---|
| reads, fipa-query | query-ref: `bb-query`; inform: `bb-rows` |
| writes, fipa-request | request: `bb-create-work`, `bb-write-estimate`, `bb-assign`, `bb-write-real`, `bb-release`; inform: `bb-rows` (the rows as written); failure: `bb-error` |
| progress, fipa-subscribe | subscribe: `bb-watch`; agree, then inform: `bb-progress` now and after every write that changes it; refuse: `bb-error`; failure: `bb-error` `subscription-ended` (lease over, or replaced by a newer subscriber) |

A subscription to a work's progress also ends with the subscriber's XMPP session (it sends the
Blackboard directed presence; the server says when the session ends) and with cancel.

The writer is the message's sender: only the Master creates works, assigns and releases, and
T_real (`bb-write-real`) is written for the agent assigned to the task, by that agent or by the
Master naming it (`agent`: the Master journals the tile it accepted; see
`magarro.agents.work_progress`); no one else may name an agent.
"""

from __future__ import annotations

from enum import StrEnum
from typing import Annotated

from msgspec import Meta

from magarro.ontology.language import Ontology, Term, register_ontology
from magarro.ontology.rendering import MAX_TASKS, Id, Seconds, Text, TileResult

ONTOLOGY_NAME = "magarro-blackboard"

Size = Annotated[int, Meta(ge=1, le=1 << 32)]
Complexity = Annotated[float, Meta(ge=0, le=1)]
Agent = Annotated[str, Meta(min_length=1, max_length=3071)]  # a JID


class TaskState(StrEnum):
    OPEN = "open"            # waiting for an auction
    ASSIGNED = "assigned"    # awarded to `agent`, not finished yet
    DONE = "done"            # T_real written by the assigned agent
    FAILED = "failed"        # given up: the work failed


class Order(StrEnum):
    ID_TASK = "id-task"
    COMPLEXITY_DESC = "complexity-desc"   # most complex first, then by task id


class BbErrorReason(StrEnum):
    UNKNOWN_WORK = "unknown-work"
    UNKNOWN_TASK = "unknown-task"
    UNAUTHORISED = "unauthorised"    # e.g. T_real from an agent the task is not assigned to
    WRONG_STATE = "wrong-state"      # e.g. assigning a task that is done
    CONFLICT = "conflict"            # a work created again with different tasks
    BAD_VALUE = "unrecognised-value" # e.g. a time that is not a positive finite number
    SUBSCRIPTION_ENDED = "subscription-ended"  # a bb-watch's lease ran out, or it was replaced
    TOO_MANY = "too-many-subscriptions"        # the Blackboard's bound on all bb-watches
    INTERNAL_ERROR = "internal-error"


class _Value(Term, omit_defaults=True, kw_only=True):
    """Terms of this ontology leave out defaults on the wire; `kw_only` is repeated per class
    because msgspec does not inherit it."""


class BbTask(_Value, tag="bb-task", kw_only=True):
    id_task: Id
    size: Size
    complexity: Complexity


class BbRow(_Value, tag="bb-row", kw_only=True):
    id_work: Id
    id_task: Id
    size: Size
    complexity: Complexity
    t_est: Seconds | None = None
    t_real: Seconds | None = None
    agent: Agent | None = None
    state: TaskState = TaskState.OPEN
    attempts: Annotated[int, Meta(ge=0)] = 0
    result: TileResult | None = None


class BbQuery(_Value, tag="bb-query", kw_only=True):
    """Rows of one work, optionally one task or one state, in an order, at most `limit`.

    By work: `{id-work}`; by task: `{id-work, id-task}`; open tasks by complexity:
    `{id-work, state: "open", order: "complexity-desc"}`.
    """

    id_work: Id
    id_task: Id | None = None
    state: TaskState | None = None
    order: Order = Order.ID_TASK
    limit: Annotated[int, Meta(ge=1, le=MAX_TASKS)] | None = None
    offset: Annotated[int, Meta(ge=0)] = 0
    with_results: bool = False  # include each done row's tile result (about 1 KB a row)


class BbRows(_Value, tag="bb-rows", kw_only=True):
    """Rows that matched, from `offset`. An ACL content is bounded (64 KiB), so the Blackboard
    answers a page; `next_offset` is where the next page starts, None after the last."""

    rows: tuple[BbRow, ...] = ()
    total: Annotated[int, Meta(ge=0)] = 0
    next_offset: Annotated[int, Meta(ge=0)] | None = None


class BbCreateWork(_Value, tag="bb-create-work", kw_only=True):
    """Master: the work's tasks, all open. Creating the same work again with the same tasks is a
    no-op that answers its current rows (a restarted Master); with other tasks it is a conflict."""

    id_work: Id
    tasks: Annotated[tuple[BbTask, ...], Meta(min_length=1, max_length=MAX_TASKS)]


class BbAddPass(_Value, tag="bb-add-pass", kw_only=True):
    """Master: a top-up pass `pass_index` (>= 1) of task `id_task`, a new open row named
    `pass_row_id(id_task, pass_index)` with the task's size and complexity (adding it again is a
    no-op: a restarted Master)."""

    id_work: Id
    id_task: Id
    pass_index: Annotated[int, Meta(ge=1, le=4096)]


class BbWriteEstimate(_Value, tag="bb-write-estimate", kw_only=True):
    """A render agent's profiled T_est for a task that is not finished."""

    id_work: Id
    id_task: Id
    t_est: Seconds


class BbAssign(_Value, tag="bb-assign", kw_only=True):
    """Master: the task is awarded to `agent` (open -> assigned; attempts + 1)."""

    id_work: Id
    id_task: Id
    agent: Agent


class BbWriteReal(_Value, tag="bb-write-real", kw_only=True):
    """The task is finished in `t_real` seconds (assigned -> done): written by the Master, the
    journal of the tile it accepted from `agent` (the assignee), or by the assigned agent
    itself (`agent` left out: the writer is the sender)."""

    id_work: Id
    id_task: Id
    t_real: Seconds
    result: TileResult | None = None
    agent: Agent | None = None


class BbRelease(_Value, tag="bb-release", kw_only=True):
    """Master: the assigned agent failed, timed out or vanished: the task goes back to open for
    a new auction, or to failed when `give_up` (the work is given up)."""

    id_work: Id
    id_task: Id
    reason: Text = ""
    give_up: bool = False


MAX_WATCH_S = 7 * 24 * 3600.0


class BbWatch(_Value, tag="bb-watch", kw_only=True):
    """fipa-subscribe: the work's `bb-progress` now and after each change, for `lease` seconds
    (a work that does not exist yet counts as 0 tasks: it is being analysed)."""

    id_work: Id
    lease: Annotated[float, Meta(gt=0, le=MAX_WATCH_S)] = 24 * 3600.0


Count = Annotated[int, Meta(ge=0)]


class BbProgress(_Value, tag="bb-progress", kw_only=True):
    """How many of the work's tasks are in each state, and how many have a T_est."""

    id_work: Id
    total: Count = 0
    open: Count = 0
    assigned: Count = 0
    done: Count = 0
    failed: Count = 0
    estimated: Count = 0


class BbError(_Value, tag="bb-error", kw_only=True):
    reason: BbErrorReason
    detail: Text = ""


Content = (BbQuery | BbRows | BbCreateWork | BbAddPass | BbWriteEstimate | BbAssign | BbWriteReal
           | BbRelease | BbError | BbWatch | BbProgress)

BLACKBOARD = register_ontology(Ontology(
    ONTOLOGY_NAME, BbQuery, BbRows, BbCreateWork, BbAddPass, BbWriteEstimate, BbAssign,
    BbWriteReal, BbRelease, BbError, BbWatch, BbProgress, BbRow, BbTask))
