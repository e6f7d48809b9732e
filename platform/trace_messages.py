"""Reading an ACL trace (docs/trace-format.md) into one value per message.

A trace holds `send` and `recv` records; both sides of one message share its `msg_id`, and one
message to several receivers has one `msg_id`. The viewer and the checker want one value per
message: `merge_records` joins the records of a message, keeps the sender's time when the send was
recorded (else the earliest receipt) and lists who recorded its receipt. Unknown fields and the
`run` record are skipped; a line that is not a record becomes a `TraceProblem`, never an error.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path


class TraceError(Exception):
    """A trace file that cannot be read at all (missing, a directory, not text)."""


@dataclass(frozen=True, kw_only=True, slots=True)
class TraceRecord:
    """One `send` or `recv` line of a trace, its unknown fields dropped."""

    line: int
    t: float
    event: str
    agent: str
    msg_id: str
    performative: str
    sender: str
    receivers: tuple[str, ...]
    reply_to: tuple[str, ...] = ()
    protocol: str = ""
    conversation_id: str = ""
    reply_with: str = ""
    in_reply_to: str = ""
    reply_by: str | None = None
    ontology: str = ""
    language: str = ""
    content: str = ""
    content_size: int = 0
    truncated: bool = False


@dataclass(frozen=True, kw_only=True, slots=True)
class TraceProblem:
    """A line of the trace that is not a readable record."""

    line: int
    reason: str


@dataclass(frozen=True, kw_only=True, slots=True)
class TraceMessage:
    """One ACL message of a trace: its send and receipt records joined.

    `t` is the send time when the sender recorded it, else the earliest receipt. `received`
    lists (agent, time) of each recorded receipt. `index` is the position in time order.
    """

    index: int
    msg_id: str
    t: float
    performative: str
    sender: str
    receivers: tuple[str, ...]
    reply_to: tuple[str, ...] = ()
    protocol: str = ""
    conversation_id: str = ""
    reply_with: str = ""
    in_reply_to: str = ""
    reply_by: str | None = None
    ontology: str = ""
    language: str = ""
    content: str = ""
    content_size: int = 0
    truncated: bool = False
    sent_at: float | None = None
    received: tuple[tuple[str, float], ...] = ()
    line: int = 0

    @property
    def reply_by_time(self) -> float | None:
        """reply-by as Unix seconds, or None when absent or unreadable."""
        return parse_reply_by(self.reply_by)

    def to_json(self) -> dict:
        return {
            "index": self.index, "msg_id": self.msg_id, "t": self.t,
            "performative": self.performative, "sender": self.sender,
            "receivers": list(self.receivers), "reply_to": list(self.reply_to),
            "protocol": self.protocol, "conversation_id": self.conversation_id,
            "reply_with": self.reply_with, "in_reply_to": self.in_reply_to,
            "reply_by": self.reply_by, "ontology": self.ontology, "language": self.language,
            "content": self.content, "content_size": self.content_size,
            "truncated": self.truncated, "sent_at": self.sent_at,
            "received": [list(pair) for pair in self.received], "line": self.line,
        }


@dataclass(frozen=True, kw_only=True, slots=True)
class Trace:
    """A whole trace: its messages in time order, the lines it could not read, its run record."""

    messages: tuple[TraceMessage, ...]
    problems: tuple[TraceProblem, ...] = ()
    run: dict = field(default_factory=dict)


def bare_jid(jid: str) -> str:
    return jid.split("/", 1)[0]


def parse_reply_by(value: str | None) -> float | None:
    if not value:
        return None
    try:
        moment = datetime.fromisoformat(value.replace("Z", "+00:00"))
    except ValueError:
        return None
    if moment.tzinfo is None:
        moment = moment.replace(tzinfo=timezone.utc)
    return moment.timestamp()


def _strings(value: object, name: str) -> tuple[str, ...]:
    if value is None:
        return ()
    if isinstance(value, str):
        return (bare_jid(value),) if value else ()
    if not isinstance(value, list) or not all(isinstance(item, str) for item in value):
        raise ValueError(f"{name} is not a list of strings")
    return tuple(bare_jid(item) for item in value)


def _text(data: dict, name: str) -> str:
    value = data.get(name, "")
    if value is None:
        return ""
    if not isinstance(value, str):
        raise ValueError(f"{name} is not a string")
    return value


def parse_record(text: str, line: int) -> TraceRecord | TraceProblem | None:
    """One line of a trace: a record, a problem, or None for a blank line or a `run` record."""
    if not text.strip():
        return None
    try:
        data = json.loads(text)
    except ValueError as error:
        return TraceProblem(line=line, reason=f"not JSON ({error.msg})")
    if not isinstance(data, dict):
        return TraceProblem(line=line, reason="not a JSON object")
    event = data.get("event")
    if event == "run":
        return None
    if event not in ("send", "recv"):
        return TraceProblem(line=line, reason=f"unknown event {event!r}")
    try:
        t = data.get("t")
        if isinstance(t, bool) or not isinstance(t, int | float) or not math.isfinite(t):
            raise ValueError("t is not a finite number")
        performative = _text(data, "performative")
        if not performative:
            raise ValueError("performative is missing")
        size = data.get("content_size", 0)
        if isinstance(size, bool) or not isinstance(size, int):
            size = 0
        reply_by = data.get("reply_by")
        if reply_by is not None and not isinstance(reply_by, str):
            raise ValueError("reply_by is not a string")
        return TraceRecord(
            line=line, t=float(t), event=event, agent=bare_jid(_text(data, "agent")),
            msg_id=_text(data, "msg_id"), performative=performative,
            sender=bare_jid(_text(data, "sender")),
            receivers=_strings(data.get("receivers"), "receivers"),
            reply_to=_strings(data.get("reply_to"), "reply_to"),
            protocol=_text(data, "protocol"), conversation_id=_text(data, "conversation_id"),
            reply_with=_text(data, "reply_with"), in_reply_to=_text(data, "in_reply_to"),
            reply_by=reply_by or None, ontology=_text(data, "ontology"),
            language=_text(data, "language"), content=_text(data, "content"),
            content_size=size, truncated=bool(data.get("truncated", False)),
        )
    except ValueError as error:
        return TraceProblem(line=line, reason=str(error))


def parse_lines(lines: Iterable[str], first_line: int = 1
                ) -> tuple[list[TraceRecord], list[TraceProblem], dict]:
    records: list[TraceRecord] = []
    problems: list[TraceProblem] = []
    run: dict = {}
    for number, text in enumerate(lines, start=first_line):
        parsed = parse_record(text, number)
        if isinstance(parsed, TraceRecord):
            records.append(parsed)
        elif isinstance(parsed, TraceProblem):
            problems.append(parsed)
        elif not run and text.strip():
            try:
                run = json.loads(text)
            except ValueError:
                pass
    return records, problems, run


class _Draft:
    """The records of one message seen so far (mutable while a trace is being read)."""

    __slots__ = ("key", "record", "sent", "received")

    def __init__(self, key: str, record: TraceRecord) -> None:
        self.key = key
        self.record = record  # the sender's record once seen, else the first receipt
        self.sent = record.event == "send"
        self.received: dict[str, TraceRecord] = {}
        if not self.sent:
            self.received[record.agent] = record

    def message(self, index: int = 0) -> TraceMessage:
        r = self.record
        receipts = sorted((rec.t, agent) for agent, rec in self.received.items())
        t = r.t if self.sent else receipts[0][0]
        line = r.line if self.sent else min(rec.line for rec in self.received.values())
        return TraceMessage(
            index=index, msg_id=self.key, t=t, performative=r.performative, sender=r.sender,
            receivers=r.receivers, reply_to=r.reply_to, protocol=r.protocol,
            conversation_id=r.conversation_id, reply_with=r.reply_with,
            in_reply_to=r.in_reply_to, reply_by=r.reply_by, ontology=r.ontology,
            language=r.language, content=r.content, content_size=r.content_size,
            truncated=r.truncated, sent_at=r.t if self.sent else None,
            received=tuple((agent, rt) for rt, agent in receipts), line=line)

    def sort_key(self) -> tuple[float, int]:
        if self.sent:
            return self.record.t, self.record.line
        first = min(self.received.values(), key=lambda rec: (rec.t, rec.line))
        return first.t, first.line


class MessageJoiner:
    """Joins records into messages as they come, for a file read whole or tailed live.

    `add` returns the msg_id of the message the record opened or changed, or None for a record
    that repeats one already joined (the same agent recording the same event twice).
    """

    def __init__(self) -> None:
        self._drafts: dict[str, _Draft] = {}

    def __len__(self) -> int:
        return len(self._drafts)

    def message(self, msg_id: str) -> TraceMessage:
        return self._drafts[msg_id].message()

    def messages(self) -> tuple[TraceMessage, ...]:
        ordered = sorted(self._drafts.values(), key=_Draft.sort_key)
        return tuple(draft.message(i) for i, draft in enumerate(ordered))

    def add(self, record: TraceRecord) -> str | None:
        key = record.msg_id or f"line-{record.line}"
        draft = self._drafts.get(key)
        if draft is None:
            self._drafts[key] = _Draft(key, record)
            return key
        if record.event == "send":
            if draft.sent:
                return None
            # The sender's own record is the reference for the message's fields and time.
            draft.record, draft.sent = record, True
            return key
        if record.agent in draft.received:
            return None
        draft.received[record.agent] = record
        return key


def merge_records(records: Iterable[TraceRecord]) -> tuple[TraceMessage, ...]:
    joiner = MessageJoiner()
    for record in records:
        joiner.add(record)
    return joiner.messages()


def _read_lines(path: Path) -> Iterator[str]:
    try:
        with path.open("r", encoding="utf-8", errors="replace") as stream:
            yield from stream
    except FileNotFoundError:
        raise TraceError(f"no trace file at {path}") from None
    except IsADirectoryError:
        raise TraceError(f"{path} is a directory, not a trace file") from None
    except OSError as error:
        raise TraceError(f"cannot read {path}: {error.strerror}") from None


def read_trace(path: str | Path) -> Trace:
    """Read a whole trace file. Raises TraceError only when the file cannot be read at all."""
    records, problems, run = parse_lines(_read_lines(Path(path)))
    return Trace(messages=merge_records(records), problems=tuple(problems), run=run)


def trace_from_lines(lines: Iterable[str]) -> Trace:
    records, problems, run = parse_lines(lines)
    return Trace(messages=merge_records(records), problems=tuple(problems), run=run)
