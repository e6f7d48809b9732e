"""What every conversation object shares: the actions it returns and the events it reports.

A conversation object (`dialogue.DialogueInitiator`, `contract_net_initiator.ContractNetInitiator`,
`responder.ResponderSessions`) does no I/O: it is fed each incoming message and each clock value
(`now`, Unix seconds, the clock of reply-by) and returns `Actions`: the ACL messages to send, in
order, what happened (`events`), and one log line per state change. A driver (the SPADE agent,
or a test) sends the messages, wakes the object at `wake_at`, and reacts to the events. Content
is decoded and encoded by callables the driver passes in (ontology codecs, pure functions).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime, timezone
from typing import Any

from magarro.ontology.errors import ERROR_ONTOLOGY, error_content
from magarro.platform.acl import AclMessage, Performative
from magarro.platform.interaction import ContractNetOutcome, Incoming, Outcome, Proposal
from magarro.platform.protocols.table import Move, Side

__all__ = ["Actions", "Agreed", "Decode", "Ended", "Notified", "ProposalsDue", "ResultIn",
           "not_understood", "utc_at"]

Decode = Callable[[AclMessage], Any]  # raises ContentError when the content does not decode


@dataclass(frozen=True, slots=True)
class Agreed:
    """The responder agreed (a request's result, or a subscription's notifications, follow)."""

    outcome: Outcome


@dataclass(frozen=True, slots=True)
class Notified:
    """One notification of an active subscription."""

    incoming: Incoming


@dataclass(frozen=True, slots=True)
class ProposalsDue:
    """Every responder of this contract-net round answered or timed out: the initiator must
    `decide` on these proposals."""

    proposals: tuple[Proposal, ...]
    round: int


@dataclass(frozen=True, slots=True)
class ResultIn:
    """An accepted responder's inform or failure."""

    incoming: Incoming


@dataclass(frozen=True, slots=True)
class Ended:
    """The conversation is over; nothing more will be sent or awaited."""

    outcome: Outcome | ContractNetOutcome


Event = Agreed | Notified | ProposalsDue | ResultIn | Ended


@dataclass(frozen=True, slots=True)
class Actions:
    send: tuple[AclMessage, ...] = ()
    events: tuple[Event, ...] = ()
    log: tuple[tuple[bool, str], ...] = ()  # (ok, line): info when ok, warning otherwise

    def __add__(self, other: Actions) -> Actions:
        return Actions(self.send + other.send, self.events + other.events, self.log + other.log)

    @property
    def ended(self) -> Ended | None:
        return next((e for e in self.events if isinstance(e, Ended)), None)


NONE = Actions()


def logged(move: Move, msg: AclMessage, peer: str, role: Side) -> Actions:
    return Actions(log=((move.ok, move.log_line(msg.conversation_id, role, peer)),))


def not_understood(msg: AclMessage, sender: str, reason: str) -> Actions:
    """The not-understood answering `msg`; nothing when `msg` is itself one (no loops)."""
    if msg.performative is Performative.NOT_UNDERSTOOD:
        return Actions(log=((True, f"conv={msg.conversation_id[:8]} ignored not-understood "
                                   f"from {msg.sender}: {reason}"),))
    return Actions(send=(msg.reply(Performative.NOT_UNDERSTOOD, sender=sender,
                                   content=error_content(reason), ontology=ERROR_ONTOLOGY),))


def utc_at(unix_seconds: float) -> datetime:
    return datetime.fromtimestamp(unix_seconds, timezone.utc)


def bare(jid: str) -> str:
    return jid.split("/", 1)[0]
