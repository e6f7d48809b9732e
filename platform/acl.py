"""FIPA ACL messages (SC00061) with the 22 communicative acts of SC00037.

An `AclMessage` is an immutable, keyword-only value. It knows nothing of XMPP: the one module
that converts to and from SPADE messages is `magarro.platform.codec`.
"""

from __future__ import annotations

import dataclasses
import uuid
from dataclasses import dataclass, field
from datetime import datetime, timezone
from enum import StrEnum


class Performative(StrEnum):
    """The FIPA communicative acts (SC00037), spelled as on the wire."""

    ACCEPT_PROPOSAL = "accept-proposal"
    AGREE = "agree"
    CANCEL = "cancel"
    CFP = "cfp"
    CONFIRM = "confirm"
    DISCONFIRM = "disconfirm"
    FAILURE = "failure"
    INFORM = "inform"
    INFORM_IF = "inform-if"
    INFORM_REF = "inform-ref"
    NOT_UNDERSTOOD = "not-understood"
    PROPAGATE = "propagate"
    PROPOSE = "propose"
    PROXY = "proxy"
    QUERY_IF = "query-if"
    QUERY_REF = "query-ref"
    REFUSE = "refuse"
    REJECT_PROPOSAL = "reject-proposal"
    REQUEST = "request"
    REQUEST_WHEN = "request-when"
    REQUEST_WHENEVER = "request-whenever"
    SUBSCRIBE = "subscribe"


# Content larger than this is refused before sending: XMPP servers cap stanza sizes (Prosody's
# default is 256 KiB) and large payloads travel out of band, by reference
# (docs/measured-facts.md#xmpp-servers).
MAX_CONTENT_BYTES = 64 * 1024

CONTENT_LANGUAGE = "json"


class AclError(ValueError):
    """An ACL message that cannot be built or sent as asked."""


def new_id(prefix: str = "") -> str:
    """A globally unique identifier for conversation-ids and reply-with values."""
    return f"{prefix}{uuid.uuid4().hex}"


def utc_now() -> datetime:
    return datetime.now(timezone.utc)


@dataclass(frozen=True, kw_only=True, slots=True)
class AclMessage:
    """One ACL message with every SC00061 parameter.

    Agent identifiers are XMPP JIDs (bare `name@domain` or full `name@domain/resource`).
    `content` is the encoded content string (JSON for the platform's ontologies);
    `reply_by` is an aware UTC datetime or None.
    """

    performative: Performative
    sender: str = ""
    receivers: tuple[str, ...] = ()
    reply_to: tuple[str, ...] = ()
    content: str = ""
    language: str = CONTENT_LANGUAGE
    encoding: str = ""
    ontology: str = ""
    protocol: str = ""
    conversation_id: str = ""
    reply_with: str = ""
    in_reply_to: str = ""
    reply_by: datetime | None = None
    # Parameters outside SC00061 ("X-" user-defined parameters), as (name, value) pairs.
    user_params: tuple[tuple[str, str], ...] = field(default=())

    def __post_init__(self) -> None:
        if not isinstance(self.performative, Performative):
            try:
                object.__setattr__(self, "performative", Performative(self.performative))
            except ValueError:
                raise AclError(f"unknown performative {self.performative!r}") from None
        for name in ("receivers", "reply_to", "user_params"):
            value = getattr(self, name)
            if isinstance(value, str):
                raise AclError(f"{name} must be a sequence of JIDs, not the string {value!r}")
            object.__setattr__(self, name, tuple(value))
        if self.reply_by is not None and self.reply_by.tzinfo is None:
            raise AclError("reply_by must be timezone-aware (UTC)")
        size = len(self.content.encode("utf-8"))
        if size > MAX_CONTENT_BYTES:
            raise AclError(
                f"content of {size} bytes exceeds the {MAX_CONTENT_BYTES}-byte limit; "
                "send large payloads by reference (Model Repository)"
            )

    def replace(self, **changes) -> AclMessage:
        return dataclasses.replace(self, **changes)

    def reply(self, performative: Performative, *, content: str = "", sender: str = "",
              reply_with: str = "", reply_by: datetime | None = None,
              ontology: str | None = None) -> AclMessage:
        """The reply to this message: to its reply-to (or sender), same conversation and
        protocol, in-reply-to this message's reply-with."""
        return AclMessage(
            performative=performative,
            sender=sender or (self.receivers[0] if self.receivers else ""),
            receivers=self.reply_to or (self.sender,),
            content=content,
            language=self.language,
            encoding=self.encoding,
            ontology=self.ontology if ontology is None else ontology,
            protocol=self.protocol,
            conversation_id=self.conversation_id,
            reply_with=reply_with,
            in_reply_to=self.reply_with,
            reply_by=reply_by,
        )
