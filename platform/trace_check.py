"""The conversation checker: every conversation of a trace replayed against its protocol table.

A conversation is the set of messages sharing a conversation-id. Its initiator is the sender of
its first message; each other party holds one dialogue with the initiator (JADE's one session per
responder), and every dialogue is replayed through the protocol's state table, looked up by
protocol name in `magarro.platform.protocols`. This module holds no protocol rule of its own: a
move is legal exactly when the table has it. What it adds is what a table cannot see from a
single move: in-reply-to against reply-with, replies after reply-by, conversations never closed,
unknown protocols, messages without a conversation-id, and unreadable lines of the trace.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from enum import StrEnum

from magarro.platform.trace_messages import Trace, TraceMessage
from magarro.platform.trace_replay import DialogueTable, lookup_table


class ViolationKind(StrEnum):
    OUT_OF_SEQUENCE = "out-of-sequence"
    MISSING_IN_REPLY_TO = "missing-in-reply-to"
    WRONG_IN_REPLY_TO = "wrong-in-reply-to"
    LATE_REPLY = "late-reply"
    NEVER_CLOSED = "never-closed"
    UNKNOWN_PROTOCOL = "unknown-protocol"
    NO_CONVERSATION_ID = "no-conversation-id"
    PROTOCOL_CHANGED = "protocol-changed"
    BAD_RECORD = "bad-record"


@dataclass(frozen=True, kw_only=True, slots=True)
class Violation:
    """One broken rule and the message it concerns (msg_id empty only for a bad record)."""

    kind: ViolationKind
    detail: str
    msg_id: str = ""
    index: int = -1
    line: int = 0
    conversation_id: str = ""
    protocol: str = ""

    def describe(self, messages: dict[str, TraceMessage] | None = None) -> str:
        where = f"line {self.line}"
        if self.msg_id:
            where = f"message {self.msg_id} (#{self.index}, line {self.line})"
            message = (messages or {}).get(self.msg_id)
            if message is not None:
                where += (f" {message.performative} {message.sender} -> "
                          f"{','.join(message.receivers)}")
        conversation = f" conv={self.conversation_id}" if self.conversation_id else ""
        return f"{self.kind}: {where}{conversation}: {self.detail}"

    def to_json(self) -> dict:
        return {"kind": str(self.kind), "detail": self.detail, "msg_id": self.msg_id,
                "index": self.index, "line": self.line,
                "conversation_id": self.conversation_id, "protocol": self.protocol}


@dataclass(frozen=True, kw_only=True, slots=True)
class CheckReport:
    violations: tuple[Violation, ...]
    conversations: int
    checked_messages: int
    unchecked_messages: int

    @property
    def ok(self) -> bool:
        return not self.violations


def _violation(kind: ViolationKind, message: TraceMessage, detail: str,
               protocol: str = "") -> Violation:
    return Violation(kind=kind, detail=detail, msg_id=message.msg_id, index=message.index,
                     line=message.line, conversation_id=message.conversation_id,
                     protocol=protocol or message.protocol)


def check_trace(trace: Trace, *, lookup: Callable[[str], DialogueTable | None] = lookup_table,
                include_open: bool = True) -> CheckReport:
    """Every violation of the trace, in the order of the messages they concern.

    `include_open=False` leaves out never-closed conversations (for a trace still being written).
    """
    violations = [Violation(kind=ViolationKind.BAD_RECORD, detail=problem.reason,
                            line=problem.line) for problem in trace.problems]
    conversations: dict[str, list[TraceMessage]] = {}
    unchecked = 0
    for message in trace.messages:
        if message.conversation_id:
            conversations.setdefault(message.conversation_id, []).append(message)
        elif message.protocol:
            violations.append(_violation(
                ViolationKind.NO_CONVERSATION_ID, message,
                f"a {message.protocol} message without a conversation-id"))
        else:
            unchecked += 1
    checked = 0
    for messages in conversations.values():
        protocol = next((m.protocol for m in messages if m.protocol), "")
        if not protocol:
            unchecked += len(messages)
            continue
        checked += len(messages)
        violations.extend(check_conversation(messages, protocol, lookup=lookup,
                                             include_open=include_open))
    violations.sort(key=lambda v: (v.index if v.msg_id else -1, v.line))
    return CheckReport(violations=tuple(violations), conversations=len(conversations),
                       checked_messages=checked, unchecked_messages=unchecked)


class _Dialogue:
    """The initiator's exchange with one party, as replayed so far."""

    __slots__ = ("party", "state", "last", "reply_withs", "answered")

    def __init__(self, party: str, state: object) -> None:
        self.party = party
        self.state = state
        # Keyed by side (True: the initiator's): the latest message, and messages by reply-with.
        self.last: dict[bool, TraceMessage] = {}
        self.reply_withs: dict[bool, dict[str, TraceMessage]] = {True: {}, False: {}}
        self.answered: set[str] = set()  # msg_ids whose first answer was seen


def check_conversation(messages: Iterable[TraceMessage], protocol: str, *,
                       lookup: Callable[[str], DialogueTable | None] = lookup_table,
                       include_open: bool = True) -> list[Violation]:
    """The violations of one conversation (its messages in time order)."""
    messages = list(messages)
    table = lookup(protocol)
    if table is None:
        return [_violation(ViolationKind.UNKNOWN_PROTOCOL, messages[0],
                           f"no protocol table for {protocol!r}", protocol)]
    found: list[Violation] = []
    initiator = messages[0].sender
    dialogues: dict[str, _Dialogue] = {}
    for message in messages:
        if message.protocol and message.protocol != protocol:
            found.append(_violation(
                ViolationKind.PROTOCOL_CHANGED, message,
                f"protocol {message.protocol!r} in a {protocol} conversation", protocol))
            continue
        by_initiator = message.sender == initiator
        if by_initiator:
            parties = [r for r in message.receivers if r != initiator] or list(message.receivers)
        else:
            parties = [message.sender]
        _check_reply(message, by_initiator, parties, dialogues, protocol, found)
        for party in parties:
            dialogue = dialogues.get(party)
            if dialogue is None:
                dialogue = dialogues[party] = _Dialogue(party, table.initial)
            moved = table.step(dialogue.state, message.performative, by_initiator)
            if moved is None:
                role = "initiator" if by_initiator else "participant"
                allowed = ", ".join(table.expected(dialogue.state, by_initiator)) or "nothing"
                found.append(_violation(
                    ViolationKind.OUT_OF_SEQUENCE, message,
                    f"{message.performative} from the {role} in state "
                    f"{table.state_name(dialogue.state)} (with {party}); allowed: {allowed}",
                    protocol))
            else:
                dialogue.state = moved
            dialogue.last[by_initiator] = message
            if message.reply_with:
                dialogue.reply_withs[by_initiator][message.reply_with] = message
    if include_open:
        for dialogue in dialogues.values():
            if not table.is_final(dialogue.state):
                last = max(dialogue.last.values(), key=lambda m: m.index)
                found.append(_violation(
                    ViolationKind.NEVER_CLOSED, last,
                    f"conversation with {dialogue.party} left in state "
                    f"{table.state_name(dialogue.state)}", protocol))
    return found


def _check_reply(message: TraceMessage, by_initiator: bool, parties: list[str],
                 dialogues: dict[str, _Dialogue], protocol: str,
                 found: list[Violation]) -> None:
    """in-reply-to and reply-by of a message against what the other side sent before it."""
    other = not by_initiator
    heard = [dialogues[p] for p in parties if p in dialogues and other in dialogues[p].last]
    if not heard:
        return  # an opening move: nothing to answer yet
    if message.in_reply_to:
        answered = [(d, d.reply_withs[other][message.in_reply_to]) for d in heard
                    if message.in_reply_to in d.reply_withs[other]]
        if not answered:
            found.append(_violation(ViolationKind.WRONG_IN_REPLY_TO, message,
                                    f"in-reply-to {message.in_reply_to!r} matches no "
                                    "reply-with the other side sent", protocol))
            return
    else:
        answered = [(d, d.last[other]) for d in heard]
        # A message to several parties cannot echo each one's reply-with: only single replies.
        expected = answered[0][1].reply_with
        if len(parties) == 1 and expected:
            found.append(_violation(ViolationKind.MISSING_IN_REPLY_TO, message,
                                    f"no in-reply-to; expected {expected!r} of "
                                    f"{answered[0][1].performative} {answered[0][1].msg_id}",
                                    protocol))
    for dialogue, target in answered:
        deadline = target.reply_by_time
        # reply-by bounds the first answer to a message, not every later one (an inform that
        # follows an agree answers the same request long after).
        if deadline is None or target.msg_id in dialogue.answered:
            continue
        dialogue.answered.add(target.msg_id)
        if message.t > deadline:
            found.append(_violation(
                ViolationKind.LATE_REPLY, message,
                f"sent {message.t - deadline:.3f} s after the reply-by {target.reply_by} "
                f"of {target.performative} {target.msg_id}", protocol))
