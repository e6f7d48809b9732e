"""The ACL <-> SPADE codec, in process and through SPADE's real XMPP stanza encoding."""

from datetime import datetime, timedelta, timezone
from xml.etree import ElementTree

import pytest
import slixmpp
from slixmpp.stanza import Message as StanzaMessage
from spade.message import Message

from magarro.platform.acl import AclMessage, Performative
from magarro.platform.codec import (
    CodecError, format_reply_by, from_spade, parse_reply_by, to_spade,
)

WHEN = datetime(2025, 1, 2, 3, 4, 5, 678901, tzinfo=timezone.utc)

FULL = AclMessage(
    performative=Performative.CFP, sender="master@localhost",
    receivers=("render-1@localhost", "render-2@localhost"), reply_to=("bb@localhost",),
    content='{"@type":"render-task","tile":[0,0,8,8],"note":"é ✓ \\u0001 <&>"}',
    language="json", encoding="utf-8", ontology="rendering", protocol="fipa-contract-net",
    conversation_id="c-1", reply_with="rw-1", in_reply_to="irt-0", reply_by=WHEN,
    user_params=(("X-priority", "high"),),
)


def _through_xml(spade_msg: Message) -> Message:
    """What SPADE builds on the wire (prepare), serialised to XML text and parsed back as the
    receiving agent's slixmpp client does, then SPADE's from_node."""
    client = slixmpp.ClientXMPP("master@localhost", "secret")
    stanza = spade_msg.prepare(client)
    text = str(stanza)  # as written on the stream, whose default namespace is jabber:client
    stream = ElementTree.fromstring(
        '<stream:stream xmlns="jabber:client" xmlns:stream="http://etherx.jabber.org/streams">'
        f"{text}</stream:stream>")
    parsed = StanzaMessage(xml=stream[0])
    return Message.from_node(parsed)


def test_to_spade__one_message_per_receiver():
    copies = to_spade(FULL, "m-1")
    assert [str(m.to) for m in copies] == ["render-1@localhost", "render-2@localhost"]
    assert {m.get_metadata("msg-id") for m in copies} == {"m-1"}
    assert all(m.thread == "c-1" for m in copies)


@pytest.mark.parametrize("through_xml", [False, True], ids=["in-process", "xmpp-xml"])
def test_round_trip__every_parameter_kept(through_xml):
    for copy in to_spade(FULL, "m-1"):
        received = _through_xml(copy) if through_xml else copy
        envelope = from_spade(received)
        assert envelope.acl == FULL
        assert envelope.msg_id == "m-1"
        assert envelope.to == str(copy.to)


@pytest.mark.parametrize("through_xml", [False, True], ids=["in-process", "xmpp-xml"])
def test_round_trip__minimal_message__defaults_and_no_empty_metadata(through_xml):
    msg = AclMessage(performative=Performative.INFORM, sender="a@localhost",
                     receivers=("b@localhost",))
    (copy,) = to_spade(msg, "m-2")
    assert "" not in copy._metadata.values()
    assert copy.thread is None
    received = _through_xml(copy) if through_xml else copy
    assert from_spade(received).acl == msg


def test_xml__full_jid_sender__kept_bare():
    (copy,) = to_spade(FULL.replace(receivers=("render-1@localhost",)), "m")
    copy.sender = "master@localhost/res-1"
    assert from_spade(_through_xml(copy)).acl.sender == "master@localhost"


@pytest.mark.parametrize("bad", ["\x00", "\x1b[0m", "\x0c", "\ufffe"])
def test_to_spade__control_character_in_content__refused(bad):
    with pytest.raises(CodecError, match="XMPP cannot carry"):
        to_spade(FULL.replace(content=f"abc{bad}"), "m")


def test_to_spade__control_character_in_parameter__refused():
    with pytest.raises(CodecError, match="parameter conversation-id"):
        to_spade(FULL.replace(conversation_id="c\x01"), "m")


def test_to_spade__tab_and_newline__carried():
    msg = FULL.replace(content="a\tb\nc", receivers=("b@localhost",))
    (copy,) = to_spade(msg, "m")
    assert from_spade(_through_xml(copy)).acl.content == "a\tb\nc"


def test_to_spade__no_receiver__refused():
    with pytest.raises(CodecError, match="no receiver"):
        to_spade(FULL.replace(receivers=()), "m")


def test_to_spade__user_param_without_x_prefix__refused():
    with pytest.raises(CodecError, match="must start with 'X-'"):
        to_spade(FULL.replace(user_params=(("priority", "1"),)), "m")


@pytest.mark.parametrize("metadata, words", [
    ({}, "no performative"),
    ({"performative": "shout"}, "unknown performative 'shout'"),
    ({"performative": "inform", "reply-by": "tomorrow"}, "not an ISO 8601"),
    ({"performative": "inform", "reply-by": "2025-01-01T00:00:00"}, "no time zone"),
    ({"performative": "inform", "receivers": "a@x"}, "not a JSON array"),
    ({"performative": "inform", "receivers": "[1]"}, "not a JSON array"),
])
def test_from_spade__not_an_acl_message__codec_error(metadata, words):
    with pytest.raises(CodecError, match=words):
        from_spade(Message(to="b@localhost", sender="a@localhost", body="x", metadata=metadata))


def test_from_spade__thread_only__is_conversation_id():
    # a client that only sets SPADE's thread (no conversation-id key)
    received = Message(to="b@localhost", sender="a@localhost", thread="t-9",
                       metadata={"performative": "REQUEST"})
    envelope = from_spade(received)
    assert envelope.acl.conversation_id == "t-9"
    assert envelope.acl.performative is Performative.REQUEST
    assert envelope.acl.receivers == ("b@localhost",)
    assert envelope.msg_id.startswith("r-")  # made up by the receiver


def test_reply_by__format_and_parse():
    assert format_reply_by(WHEN) == "2025-01-02T03:04:05.678901Z"
    assert parse_reply_by("2025-01-02T03:04:05.678901Z") == WHEN
    plus_one = datetime(2025, 1, 2, 4, 4, 5, 678901, tzinfo=timezone(timedelta(hours=1)))
    assert parse_reply_by(plus_one.isoformat()) == WHEN


def test_xml__carriage_return__normalised_to_lf_by_xml():
    # documented: XML parsing turns a raw CR into LF; JSON content escapes CR, so it is safe
    (copy,) = to_spade(FULL.replace(content="a\r\nb", receivers=("b@localhost",)), "m")
    assert from_spade(_through_xml(copy)).acl.content == "a\nb"
