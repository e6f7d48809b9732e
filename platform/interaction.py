"""The values that agents' protocol helpers take and return (no SPADE import).

Responders: a handler receives an `Incoming` (the ACL message, its decoded content) and returns
a `Reply`, built with `agree`, `inform`, `refuse`, `failure`, `propose`:

    async def handle(incoming: Incoming) -> Reply:
        match incoming.content:
            case Register(description=d):
                return inform(Done(action=...))
            case _:
                return refuse(FailureReason(...))

`agree(then=...)` answers agree at once, then awaits `then()` (another Reply, inform or
failure) and sends it as the result. Content is an ontology term (encoded with the ontology of
the message it answers, or `ontology=` given), a ready JSON string, or None (empty content).

Initiators get an `Outcome` (`kind` = how the conversation ended: "done", "refused", "failed",
"not-understood", "timed-out", "cancelled", "cancel-failed"; the final message and its decoded
content) or, for contract net, a `ContractNetOutcome`.
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import Any

from magarro.ontology.language import ContentError, ontology_named
from magarro.platform.acl import AclMessage, Performative

__all__ = ["ContractNetOutcome", "Incoming", "Iterate", "Outcome", "Proposal", "Reply", "agree",
           "decode_content", "encode_content", "failed_because", "failure", "inform", "propose",
           "refuse", "refused_because"]


@dataclass(frozen=True, slots=True)
class Incoming:
    """A message handed to a handler: the ACL message, its decoded content (None when the
    message has no content), and its trace id."""

    message: AclMessage
    content: Any
    msg_id: str = ""

    @property
    def sender(self) -> str:
        return self.message.sender


@dataclass(frozen=True, slots=True)
class Reply:
    performative: Performative
    content: Any = None
    ontology: str | None = None
    then: Callable[[], Awaitable[Reply]] | None = None
    # "X-" parameters of the reply (a credential: the trace records contents, not these).
    user_params: tuple[tuple[str, str], ...] = ()


def agree(content: Any = None, *, then: Callable[[], Awaitable[Reply]] | None = None) -> Reply:
    return Reply(Performative.AGREE, content, then=then)


def inform(content: Any = None, *, ontology: str | None = None,
           user_params: tuple[tuple[str, str], ...] = ()) -> Reply:
    return Reply(Performative.INFORM, content, ontology, user_params=tuple(user_params))


def refuse(content: Any = None, *, ontology: str | None = None) -> Reply:
    return Reply(Performative.REFUSE, content, ontology)


def failure(content: Any = None, *, ontology: str | None = None) -> Reply:
    return Reply(Performative.FAILURE, content, ontology)


def propose(content: Any = None, *, ontology: str | None = None) -> Reply:
    return Reply(Performative.PROPOSE, content, ontology)


def refused_because(reason: str) -> Reply:
    """refuse with a `magarro-error` term: a reason for people, decodable by any client (a bare
    string as content is not JSON, and the receiver saw only "not valid JSON")."""
    return _because(Performative.REFUSE, reason)


def failed_because(reason: str) -> Reply:
    """failure with a `magarro-error` term (see `refused_because`)."""
    return _because(Performative.FAILURE, reason)


def _because(performative: Performative, reason: str) -> Reply:
    from magarro.ontology.errors import ERROR_ONTOLOGY, Error

    return Reply(performative, Error(reason=str(reason)[:4000]), ERROR_ONTOLOGY)


def _kind(state: str) -> str:
    return state.lower().replace("_", "-")


@dataclass(frozen=True, slots=True)
class Outcome:
    """How one initiated conversation ended."""

    kind: str
    message: AclMessage | None = None
    content: Any = None
    agreed: bool = False
    reason: str = ""

    @property
    def ok(self) -> bool:
        return self.kind == "done"


@dataclass(frozen=True, slots=True)
class Proposal:
    """A propose received in a contract net round."""

    sender: str
    message: AclMessage
    content: Any


@dataclass(frozen=True, slots=True)
class Iterate:
    """Returned by a proposal evaluator (iterated contract net): send a new cfp with `content`
    to the proposers in `to` (all proposers when empty); the other proposals are rejected."""

    content: Any
    to: tuple[str, ...] = ()


@dataclass(frozen=True)
class ContractNetOutcome:
    """One contract net: every responder's proposal, refusal, result or silence."""

    conversation_id: str
    proposals: dict[str, Proposal] = field(default_factory=dict)
    accepted: tuple[str, ...] = ()
    results: dict[str, Incoming] = field(default_factory=dict)   # inform after accept
    failures: dict[str, Incoming] = field(default_factory=dict)  # failure after accept
    refused: tuple[str, ...] = ()
    not_understood: tuple[str, ...] = ()
    silent: tuple[str, ...] = ()     # no answer to the cfp before its reply-by
    unfinished: tuple[str, ...] = ()  # accepted, but no result before the result timeout
    rounds: int = 1


def decode_content(msg: AclMessage, ontology: str | None = None) -> Any:
    """The decoded content of `msg` (None for empty content) in its ontology (or `ontology`);
    ContentError otherwise."""
    if not msg.content:
        return None
    name = msg.ontology or ontology or ""
    if not name:
        raise ContentError("content without an ontology")
    return ontology_named(name).decode(msg.content)


def encode_content(content: Any, ontology: str) -> str:
    """`content` as message text: "" for None, a string as it is, a term in `ontology`."""
    if content is None:
        return ""
    if isinstance(content, str):
        return content
    return ontology_named(ontology).encode(content)
