"""The one codec between ACL messages and SPADE messages (the only module that imports SPADE's
`Message`).

An `AclMessage` to n receivers becomes n SPADE messages, one per receiver (a SPADE message has
one `to`). Every ACL parameter travels in SPADE's metadata (an XEP-0004 data form titled
`spade:x:metadata` inside the XMPP `<message>`), the content in the `<body>`:

| ACL parameter     | where                                   | value                            |
|-------------------|-----------------------------------------|----------------------------------|
| performative      | metadata `performative`                 | e.g. `cfp` (always present)      |
| sender            | XMPP `from` (bare JID is kept)          |                                  |
| receiver          | XMPP `to`                               | this copy's receiver             |
| receivers         | metadata `receivers`                    | JSON array of every receiver     |
| reply-to          | metadata `reply-to`                     | JSON array of JIDs               |
| content           | XMPP `<body>`                           | text (JSON for our ontologies)   |
| language          | metadata `language`                     | `json`                           |
| encoding          | metadata `encoding`                     |                                  |
| ontology          | metadata `ontology`                     |                                  |
| protocol          | metadata `protocol`                     | e.g. `fipa-request`              |
| conversation-id   | metadata `conversation-id` and SPADE's thread (form field `_thread_node`) |    |
| reply-with        | metadata `reply-with`                   |                                  |
| in-reply-to       | metadata `in-reply-to`                  |                                  |
| reply-by          | metadata `reply-by`                     | ISO 8601 UTC, `...T12:00:00.000000Z` |
| user parameter X-y| metadata `X-y`                          |                                  |
| (trace) msg-id    | metadata `msg-id`                       | the trace's `msg_id`             |

Empty parameters are omitted (SPADE drops `""` metadata values). The codec refuses (CodecError)
text that XML 1.0 cannot carry (control characters other than tab, LF, CR; U+FFFE, U+FFFF; lone
surrogates): such a body closes the sender's XMPP connection on both pyjabber and Prosody. JSON
content never holds them raw (JSON escapes them as `\\u0000`), so this only stops bad raw
content. A carriage return in a body is turned into LF by XML parsing on the receiving side;
JSON content is unaffected (CR is escaped). Empty content travels as a body of one space (SPADE's
slixmpp client ignores a `<message>` without `<body>`); a blank body decodes as empty content.

API (stable): `to_spade(msg, msg_id) -> list[spade.message.Message]`,
`from_spade(spade_msg) -> Envelope` (CodecError when the message is not an ACL message),
`Envelope(acl, msg_id, to)`, `format_reply_by(dt)`, `parse_reply_by(text)`, `check_xml_text`.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from datetime import datetime, timezone

from spade.message import Message

from magarro.platform.acl import AclError, AclMessage, Performative, new_id

__all__ = [
    "CodecError", "Envelope", "check_xml_text", "format_reply_by", "from_spade",
    "parse_reply_by", "to_spade",
]


class CodecError(AclError):
    """A SPADE message that is not a well-formed ACL message, or an ACL message that XMPP
    cannot carry."""


# Characters XML 1.0 forbids (a stanza holding them closes the XMPP stream).
_NOT_XML = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\ufffe\uffff\ud800-\udfff]")

# Metadata keys, in the order of SC00061.
PERFORMATIVE = "performative"
RECEIVERS = "receivers"
REPLY_TO = "reply-to"
LANGUAGE = "language"
ENCODING = "encoding"
ONTOLOGY = "ontology"
PROTOCOL = "protocol"
CONVERSATION_ID = "conversation-id"
REPLY_WITH = "reply-with"
IN_REPLY_TO = "in-reply-to"
REPLY_BY = "reply-by"
MSG_ID = "msg-id"
_TEXT_KEYS = {  # metadata key -> AclMessage attribute, for the plain string parameters
    LANGUAGE: "language", ENCODING: "encoding", ONTOLOGY: "ontology", PROTOCOL: "protocol",
    CONVERSATION_ID: "conversation_id", REPLY_WITH: "reply_with", IN_REPLY_TO: "in_reply_to",
}
# slixmpp (SPADE's client) fires its "message" event only for stanzas with a <body>: a message
# without one is lost. Empty content travels as one space; a blank body decodes as "".
EMPTY_BODY = " "
_KNOWN_KEYS = {PERFORMATIVE, RECEIVERS, REPLY_TO, REPLY_BY, MSG_ID, *_TEXT_KEYS}


@dataclass(frozen=True, slots=True)
class Envelope:
    """A decoded ACL message with the trace id it travelled with and the JID it was sent to."""

    acl: AclMessage
    msg_id: str
    to: str


def check_xml_text(text: str, what: str) -> None:
    """CodecError when `text` holds a character that XML (and so XMPP) cannot carry."""
    found = _NOT_XML.search(text)
    if found:
        raise CodecError(f"{what} holds the character {found.group()!r} at offset "
                         f"{found.start()}, which XMPP cannot carry; escape it (JSON content "
                         "escapes it for you)")


def format_reply_by(when: datetime) -> str:
    return when.astimezone(timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def parse_reply_by(text: str) -> datetime:
    try:
        when = datetime.fromisoformat(text)
    except ValueError:
        raise CodecError(f"reply-by {text!r} is not an ISO 8601 date-time") from None
    if when.tzinfo is None:
        raise CodecError(f"reply-by {text!r} has no time zone (write it in UTC, ending in Z)")
    return when.astimezone(timezone.utc)


def _bare(jid: str) -> str:
    return jid.split("/", 1)[0]


def to_spade(msg: AclMessage, msg_id: str = "") -> list[Message]:
    """One SPADE message per receiver, carrying every parameter of `msg` and `msg_id`."""
    if not msg.receivers:
        raise CodecError(f"{msg.performative} message has no receiver")
    metadata = {PERFORMATIVE: str(msg.performative), MSG_ID: msg_id or new_id()}
    metadata[RECEIVERS] = json.dumps(list(msg.receivers), separators=(",", ":"))
    if msg.reply_to:
        metadata[REPLY_TO] = json.dumps(list(msg.reply_to), separators=(",", ":"))
    for key, attribute in _TEXT_KEYS.items():
        value = getattr(msg, attribute)
        if value:
            metadata[key] = value
    if msg.reply_by is not None:
        metadata[REPLY_BY] = format_reply_by(msg.reply_by)
    for name, value in msg.user_params:
        if not name.startswith(("X-", "x-")):
            raise CodecError(f"user-defined parameter {name!r} must start with 'X-'")
        if value:
            metadata[name] = value
    check_xml_text(msg.content, "content")
    for key, value in metadata.items():
        check_xml_text(key, "a parameter name")
        check_xml_text(value, f"parameter {key}")
    return [
        Message(to=receiver, sender=msg.sender or None, body=msg.content or EMPTY_BODY,
                thread=msg.conversation_id or None, metadata=dict(metadata))
        for receiver in msg.receivers
    ]


def _jid_list(value: str | None, key: str) -> tuple[str, ...]:
    if not value:
        return ()
    try:
        jids = json.loads(value)
    except ValueError:
        raise CodecError(f"parameter {key} is not a JSON array of JIDs: {value[:80]!r}") from None
    if not isinstance(jids, list) or not all(isinstance(j, str) and j for j in jids):
        raise CodecError(f"parameter {key} is not a JSON array of JIDs: {value[:80]!r}")
    return tuple(jids)


def from_spade(spade_msg: Message) -> Envelope:
    """The ACL message a SPADE message carries; CodecError naming what is wrong otherwise."""
    metadata: dict[str, str] = dict(spade_msg._metadata)  # noqa: SLF001 (no public accessor)
    sender = str(spade_msg.sender.bare) if spade_msg.sender else ""
    to = str(spade_msg.to.bare) if spade_msg.to else ""
    performative_text = metadata.get(PERFORMATIVE)
    if not performative_text:
        raise CodecError("no performative: an ACL message carries its performative in the "
                         "metadata field 'performative' (see docs/acl-over-xmpp.md)")
    try:
        performative = Performative(performative_text.lower())
    except ValueError:
        raise CodecError(f"unknown performative {performative_text[:40]!r}") from None
    receivers = _jid_list(metadata.get(RECEIVERS), RECEIVERS) or ((to,) if to else ())
    fields = {attribute: metadata.get(key, "") for key, attribute in _TEXT_KEYS.items()}
    if not fields["conversation_id"] and spade_msg.thread:
        fields["conversation_id"] = spade_msg.thread
    reply_by = parse_reply_by(metadata[REPLY_BY]) if metadata.get(REPLY_BY) else None
    user_params = tuple((k, v) for k, v in metadata.items()
                        if k not in _KNOWN_KEYS and k.lower().startswith("x-"))
    try:
        acl = AclMessage(
            performative=performative, sender=sender, receivers=receivers,
            reply_to=_jid_list(metadata.get(REPLY_TO), REPLY_TO), content="" if not (spade_msg.body or "").strip() else spade_msg.body,
            reply_by=reply_by, user_params=user_params, **fields,
        )
    except CodecError:
        raise
    except AclError as error:
        raise CodecError(str(error)) from None
    return Envelope(acl=acl, msg_id=metadata.get(MSG_ID) or new_id("r-"), to=to)


def bare(jid: str) -> str:
    """`name@domain/resource` -> `name@domain`."""
    return _bare(jid)
