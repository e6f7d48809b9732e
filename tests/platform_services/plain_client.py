"""An ACL client written only from docs/acl-over-xmpp.md: plain slixmpp, no magarro import.

Wire format used (the document's table): the content in the XMPP `<body>`, every ACL parameter
as a `text-single` field of an XEP-0004 data form (`<x xmlns="jabber:x:data" type="form">`)
whose `<title>` is `spade:x:metadata`; the conversation-id also in the field `_thread_node`.
Contents are JSON objects tagged by `"@type"` (docs/ontology-fipa-agent-management.md).
"""

from __future__ import annotations

import asyncio
import json
import ssl
import uuid
import xml.etree.ElementTree as ET

import slixmpp

DATA = "jabber:x:data"
TITLE = "spade:x:metadata"


class PlainAclClient(slixmpp.ClientXMPP):
    """Connects (registering in-band), sends ACL messages and collects the ones it receives."""

    def __init__(self, jid: str, password: str):
        super().__init__(jid, password)
        self.enable_direct_tls = False
        self.ssl_context.check_hostname = False
        self.ssl_context.verify_mode = ssl.CERT_NONE
        self.register_plugin("xep_0077")  # in-band registration
        self.register_plugin("xep_0004")
        self.inbox: asyncio.Queue = asyncio.Queue()
        self.started = asyncio.Event()
        self.add_event_handler("register", self._register)
        self.add_event_handler("session_start", self._session_start)
        self.add_event_handler("message", self._message)

    async def _register(self, _event) -> None:
        iq = self.Iq()
        iq["type"] = "set"
        iq["register"]["username"] = self.boundjid.user
        iq["register"]["password"] = self.password
        try:
            await iq.send()
        except slixmpp.exceptions.IqError:
            pass  # the account exists already

    async def _session_start(self, _event) -> None:
        self.send_presence()
        self.started.set()

    def _message(self, stanza) -> None:
        params = {}
        for form in stanza.xml.findall(f"{{{DATA}}}x"):
            title = form.find(f"{{{DATA}}}title")
            if title is None or title.text != TITLE:
                continue
            for field in form.findall(f"{{{DATA}}}field"):
                value = field.find(f"{{{DATA}}}value")
                params[field.get("var")] = value.text if value is not None else ""
        params["sender"] = str(stanza["from"].bare)
        params["content"] = stanza["body"]
        self.inbox.put_nowait(params)

    async def start(self, port: int, timeout: float = 10.0) -> None:
        self.connect(host=self.boundjid.domain, port=port)
        await asyncio.wait_for(self.started.wait(), timeout)

    def send_acl(self, to: str, performative: str, content: str, **params: str) -> str:
        """Sends one ACL message; returns its reply-with (made up unless given)."""
        params.setdefault("reply-with", uuid.uuid4().hex)
        msg = self.make_message(mto=to, mbody=content, mtype="chat")
        form = ET.Element(f"{{{DATA}}}x", {"type": "form"})
        ET.SubElement(form, f"{{{DATA}}}title").text = TITLE
        fields = {"performative": performative, "language": "json", **params}
        if "conversation-id" in params:
            fields["_thread_node"] = params["conversation-id"]
        for name, value in fields.items():
            field = ET.SubElement(form, f"{{{DATA}}}field", {"var": name, "type": "text-single"})
            ET.SubElement(field, f"{{{DATA}}}value").text = value
        msg.append(form)
        msg.send()
        return params["reply-with"]

    async def replies_to(self, reply_with: str, count: int = 1, timeout: float = 5.0) -> list:
        """The next `count` messages whose in-reply-to is `reply_with` (others are kept aside)."""
        got, aside = [], []
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout
        try:
            while len(got) < count:
                message = await asyncio.wait_for(self.inbox.get(), deadline - loop.time())
                (got if message.get("in-reply-to") == reply_with else aside).append(message)
        finally:
            for message in aside:
                self.inbox.put_nowait(message)
        return got


def content_of(message: dict):
    return json.loads(message["content"])
