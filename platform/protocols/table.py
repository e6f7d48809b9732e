"""The engine shared by every interaction protocol: state tables and sessions.

A `ProtocolTable` maps `(state, side, performative)` to the next state, where `side` is who
sends the message (the initiator or the responder) and `performative` may also be the input
event `TIMEOUT` (a reply-by deadline passed). Anything absent from the table is out of sequence.
Each protocol module (`request`, `query`, `contract_net`, `subscribe`) holds all the transition
logic of its protocol as one such table; this module holds none.

A `Session` is one initiator-responder dialogue of one conversation (contract net has one per
responder, keyed by the responder). Besides the table it checks the message links: a reply's
in-reply-to must name the reply-with of the last message the other side sent (an empty
in-reply-to is tolerated, for clients that do not set it), and a reply after the reply-by of the
message it answers is late. A rejected move leaves the session unchanged.

The conversation objects above the sessions (`dialogue`, `contract_net_initiator`, `responder`)
drive live conversations; a recorded trace is replayed against the same tables by the one
replay engine, `magarro.platform.trace_check` (through `magarro.platform.trace_replay`).

API (stable): `Side`, `TIMEOUT`, `ProtocolTable`, `Session`, `Move`, `build_table`.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from enum import StrEnum

from magarro.platform.acl import AclMessage, Performative

__all__ = ["TIMEOUT", "Move", "ProtocolTable", "Session", "Side", "build_table"]

TIMEOUT = "timeout"
NOT_UNDERSTOOD_STATE = "NOT_UNDERSTOOD"
TIMED_OUT = "TIMED_OUT"
START = "START"


class Side(StrEnum):
    INITIATOR = "initiator"
    RESPONDER = "responder"

    @property
    def other(self) -> Side:
        return Side.RESPONDER if self is Side.INITIATOR else Side.INITIATOR


Key = tuple[str, Side, str]


@dataclass(frozen=True)
class ProtocolTable:
    """All transitions of one protocol. `opening` are the performatives that may start it."""

    name: str
    transitions: Mapping[Key, str]
    terminals: frozenset[str]
    initial: str = START

    @property
    def opening(self) -> frozenset[str]:
        return frozenset(p for (s, side, p) in self.transitions
                         if s == self.initial and side is Side.INITIATOR)

    @property
    def states(self) -> frozenset[str]:
        return frozenset({self.initial, *(k[0] for k in self.transitions),
                          *self.transitions.values()})

    def next_state(self, state: str, side: Side, performative: str) -> str | None:
        return self.transitions.get((state, side, str(performative)))

    def expected(self, state: str) -> tuple[tuple[Side, str], ...]:
        """What may happen next in `state`, for messages and logs."""
        return tuple(sorted((side, p) for (s, side, p) in self.transitions if s == state))

    def is_terminal(self, state: str) -> bool:
        return state in self.terminals


def build_table(name: str, moves: Iterable[tuple[str, Side, str, str]], *, terminals: Iterable[str],
                waiting_for_responder: Iterable[str],
                waiting_for_initiator: Iterable[str] = ()) -> ProtocolTable:
    """A table from explicit moves, plus the two rules every FIPA protocol shares:
    not-understood from either side at any step after the first message ends the conversation,
    and a passed deadline ends it where one side waits for the other: the input event
    `(state, waiting side, TIMEOUT)`."""
    transitions: dict[Key, str] = {}
    for state, side, performative, after in moves:
        key = (state, side, str(performative))
        if key in transitions:
            raise ValueError(f"{name}: duplicate move {key}")
        transitions[key] = after
    terminal_set = frozenset(terminals) | {NOT_UNDERSTOOD_STATE, TIMED_OUT}
    live = {s for (s, _, _) in transitions} - {START}
    for state in live:
        for side in Side:
            transitions.setdefault((state, side, str(Performative.NOT_UNDERSTOOD)),
                                   NOT_UNDERSTOOD_STATE)
    for state in waiting_for_responder:
        transitions[(state, Side.INITIATOR, TIMEOUT)] = TIMED_OUT
    for state in waiting_for_initiator:
        transitions[(state, Side.RESPONDER, TIMEOUT)] = TIMED_OUT
    return ProtocolTable(name=name, transitions=transitions, terminals=terminal_set)


@dataclass(frozen=True, slots=True)
class Move:
    """The result of feeding one message (or TIMEOUT) to a session."""

    ok: bool
    before: str
    after: str
    performative: str
    reason: str = ""

    def log_line(self, conversation_id: str, role: Side, peer: str) -> str:
        """`conv=7f3a role=initiator CFP_SENT -> PROPOSED propose from=render-3`."""
        peer_name = peer.split("@", 1)[0]
        if self.ok:
            return (f"conv={conversation_id[:8]} role={role} {self.before} -> {self.after} "
                    f"{self.performative} peer={peer_name}")
        return (f"conv={conversation_id[:8]} role={role} {self.before} OUT_OF_SEQUENCE "
                f"{self.performative} peer={peer_name} reason={self.reason!r}")


@dataclass
class Session:
    """One initiator-responder dialogue, seen by `role` (the side this party plays)."""

    table: ProtocolTable
    role: Side = Side.INITIATOR
    state: str = START
    # reply-with of the last message each side sent, awaiting an answer from the other side
    awaiting: dict[Side, str] = field(default_factory=dict)
    # reply-by (Unix seconds) of the last message each side sent
    deadline: dict[Side, float] = field(default_factory=dict)
    history: list[Move] = field(default_factory=list)

    @property
    def done(self) -> bool:
        return self.table.is_terminal(self.state)

    def feed(self, side: Side, performative: str, *, reply_with: str = "", in_reply_to: str = "",
             reply_by: float | None = None, now: float | None = None) -> Move:
        """Applies one message sent by `side`; an illegal one leaves the session unchanged."""
        performative = str(performative)
        before = self.state
        after = self.table.next_state(before, side, performative)
        reason = ""
        if self.done:
            reason = f"the conversation is over ({before})"
        elif after is None:
            expected = ", ".join(f"{p} by {s}" for s, p in self.table.expected(before)
                                 if p != TIMEOUT) or "nothing"
            reason = f"{performative} by the {side} is out of sequence in {before} " \
                     f"(expected {expected})"
        else:
            pending = self.awaiting.get(side.other, "")
            if pending and in_reply_to and in_reply_to != pending:
                reason = f"in-reply-to {in_reply_to!r} does not answer the last message " \
                         f"({pending!r})"
            limit = self.deadline.get(side.other)
            if not reason and limit is not None and now is not None and now > limit:
                reason = f"late: {now - limit:.3f} s after reply-by"
        if reason:
            move = Move(False, before, before, performative, reason)
        else:
            self.state = after
            self.awaiting[side] = reply_with
            self.deadline.pop(side.other, None)
            if reply_by is not None:
                self.deadline[side] = reply_by
            else:
                self.deadline.pop(side, None)
            move = Move(True, before, after, performative)
        self.history.append(move)
        return move

    def timeout(self, waiting: Side | None = None) -> Move:
        """The deadline passed with no answer; `waiting` is the side whose timer fired (this
        session's own role by default)."""
        before = self.state
        after = self.table.next_state(before, waiting or self.role, TIMEOUT)
        if after is None or self.done:
            move = Move(False, before, before, TIMEOUT, f"no deadline pending in {before}")
        else:
            self.state = after
            move = Move(True, before, after, TIMEOUT)
        self.history.append(move)
        return move

    def sent(self, msg: AclMessage, now: float | None = None) -> Move:
        return self._message(self.role, msg, now)

    def received(self, msg: AclMessage, now: float | None = None) -> Move:
        return self._message(self.role.other, msg, now)

    def _message(self, side: Side, msg: AclMessage, now: float | None) -> Move:
        return self.feed(side, msg.performative, reply_with=msg.reply_with,
                         in_reply_to=msg.in_reply_to,
                         reply_by=None if msg.reply_by is None else msg.reply_by.timestamp(),
                         now=now)
