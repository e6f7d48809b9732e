"""The `magarro-farm` ontology: the Master's queue of works and frames (docs/ontology-farm.md).

| conversation | performative: term |
|---|---|
| user -> Master, fipa-request | request: `submit-work`; agree; inform: `work-queued` |
| user -> Master, fipa-request | request: `control-work`; inform: `done`; failure: magarro-error |
| user -> Master, fipa-query | query-ref: `queue-query`; inform: `queue-status` |
| user -> Master, fipa-subscribe | subscribe: `queue-query`; inform: `queue-status` on each change |

A submitted work runs in the background: its progress and result are read from `queue-status`
(`work-status` per work, `frame-status` per frame with the images and report as blob refs in
the Model Repository), never from the submit conversation, which ends with `work-queued`.

A frame range renders one scene once per frame: `frame_scenes` holds one scene package per
frame of `frames` (in order), made by the client (the scene with `$frame` set, or the numbered
file of a sequence); without frames the work is one image of `request.scene`.
"""

from __future__ import annotations

from enum import StrEnum
from typing import Annotated

from msgspec import Meta

from magarro.ontology.language import Ontology, Term, register_ontology
# A work's requirement and an agent's capabilities are the rendering ontology's terms (a
# work-request carries its requirement too), listed in this ontology as well.
from magarro.ontology.rendering import (
    BlobRef, Capabilities, Id, Rectangle, Requirement, Text, WorkRequest,
)
from magarro.ontology.rendering import Tag  # noqa: F401 (re-exported: the dashboard's tags)

ONTOLOGY_NAME = "magarro-farm"

Frame = Annotated[int, Meta(ge=-1_000_000, le=1_000_000)]
Priority = Annotated[int, Meta(ge=-1000, le=1000)]
Count = Annotated[int, Meta(ge=0, le=1 << 30)]
Stamp = Annotated[float, Meta(ge=0, le=1e11)]    # seconds since the epoch; 0: not yet
MAX_FRAMES = 10_000


class _Value(Term, omit_defaults=True, kw_only=True):
    """Fields at their default are left out on the wire (as in magarro-rendering)."""


class FrameRange(_Value, tag="frame-range", kw_only=True):
    """Frames first, first + step, ... up to last (inclusive)."""

    first: Frame
    last: Frame
    step: Annotated[int, Meta(ge=1, le=1_000_000)] = 1

    def frames(self) -> list[int]:
        return list(range(self.first, self.last + 1, self.step))


class SubmitWork(_Value, tag="submit-work", kw_only=True):
    """Queue a work (request). Higher `priority` runs first; ties in submission order."""

    request: WorkRequest
    priority: Priority = 0
    frames: FrameRange | None = None
    requires: Requirement | None = None
    frame_scenes: Annotated[tuple[BlobRef, ...], Meta(max_length=MAX_FRAMES)] = ()
    output_name: Annotated[str, Meta(pattern=r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")] = "out"


class WorkQueued(_Value, tag="work-queued", kw_only=True):
    """The submitted work's id (inform after agree)."""

    work_id: Id


class Action(StrEnum):
    CANCEL = "cancel"
    PAUSE = "pause"
    RESUME = "resume"
    RETRY = "retry"


class ControlWork(_Value, tag="control-work", kw_only=True):
    """Change a queued or running work (request); inform `done` or failure with the reason."""

    work_id: Id
    action: Action


class Done(_Value, tag="done", kw_only=True):
    """The control action took effect: the work's state now."""

    work_id: Id
    state: str = ""


class QueueQuery(_Value, tag="queue-query", kw_only=True):
    """The queue as it is (query-ref), or on every change (subscribe). `work_id`: only it."""

    work_id: Id | None = None


class WorkState(StrEnum):
    QUEUED = "queued"
    RUNNING = "running"
    PAUSED = "paused"
    CANCELLED = "cancelled"
    DONE = "done"
    FAILED = "failed"


class FrameState(StrEnum):
    WAITING = "waiting"
    RUNNING = "running"
    DONE = "done"
    FAILED = "failed"
    CANCELLED = "cancelled"


class FrameStatus(_Value, tag="frame-status", kw_only=True):
    frame: Frame
    state: FrameState = FrameState.WAITING
    output_exr: BlobRef | None = None
    output_png: BlobRef | None = None
    report: BlobRef | None = None
    reason: Text = ""


class TaskView(_Value, tag="task-view", kw_only=True):
    """One task of a running frame: where it is and who renders it."""

    task_id: Id
    frame: Frame = 0
    rect: Rectangle
    state: str                    # open | assigned | done
    agent: str = ""


class WorkStatus(_Value, tag="work-status", kw_only=True):
    work_id: Id
    scene: Text = ""
    priority: Priority = 0
    state: WorkState
    frames: Annotated[tuple[FrameStatus, ...], Meta(max_length=MAX_FRAMES)] = ()
    tasks_total: Count = 0
    tasks_done: Count = 0
    submitted_at: Stamp = 0.0
    started_at: Stamp = 0.0
    finished_at: Stamp = 0.0
    waiting_for: Text = ""        # e.g. "no agent with tag gpu", "paused", "agents busy"
    preview: BlobRef | None = None
    tasks: Annotated[tuple[TaskView, ...], Meta(max_length=4096)] = ()
    reason: Text = ""             # why it failed
    output: Text = ""             # the folder on the Master's machine its frames are written to


class AgentView(_Value, tag="agent-view", kw_only=True):
    name: str
    vcp: Annotated[float, Meta(ge=0, le=1e6)] = 0.0
    credits: float = 0.0
    failures: Count = 0
    state: str = "idle"           # idle | bidding | rendering
    capabilities: Capabilities | None = None
    isolated: bool = False
    work_id: str = ""             # the work whose task it renders now


class QueueStatus(_Value, tag="queue-status", kw_only=True):
    works: Annotated[tuple[WorkStatus, ...], Meta(max_length=MAX_FRAMES)] = ()
    agents: Annotated[tuple[AgentView, ...], Meta(max_length=4096)] = ()


FARM = register_ontology(Ontology(
    ONTOLOGY_NAME, SubmitWork, WorkQueued, ControlWork, Done, QueueQuery, QueueStatus,
    WorkStatus, FrameStatus, TaskView, AgentView, Capabilities, FrameRange, Requirement))


def check(term):
    """`term` itself if it satisfies every range of the schema; ContentError otherwise."""
    FARM.decode(FARM.encode(term))
    return term


def parse_frames(text: str) -> FrameRange:
    """`--frames 1-48`, `1-48:2` or `7`: a FrameRange; ValueError naming the problem."""
    body, _, step = text.strip().partition(":")
    first, sep, last = body.partition("-") if not body.startswith("-") else (body, "", "")
    try:
        start = int(first)
        end = int(last) if sep else start
        stride = int(step) if step else 1
    except ValueError:
        raise ValueError(f"--frames {text!r}: expected FIRST-LAST[:STEP], e.g. 1-48 or 1-48:2") \
            from None
    if end < start or stride < 1:
        raise ValueError(f"--frames {text!r}: LAST must not be below FIRST and STEP must be >= 1")
    frames = FrameRange(first=start, last=end, step=stride)
    if len(frames.frames()) > MAX_FRAMES:
        raise ValueError(f"--frames {text!r}: at most {MAX_FRAMES} frames per work")
    return check(frames)
