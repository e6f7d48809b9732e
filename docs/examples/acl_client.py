"""An ACL client written only from docs/acl-over-xmpp.md: plain slixmpp, no magarro import.

    python acl_client.py --server localhost:5222 --ca-file RUN/localhost_cert.pem \
        --token-file STATE/join-token --ams ams@localhost [--df df@localhost]

It connects with STARTTLS, verifying the server against the farm's self-signed certificate
(`--ca-file`), registers its own account in-band (XEP-0077), is admitted by the AMS (a
`register` carrying the join token in `X-join-token`), offers a service at the DF, finds it
again by a DF search, and prints each answer as one JSON line. Exit 0 when every step worked,
1 with the reason otherwise. tests/security/test_example_client.py runs it on both servers.

Wire format used (the document's table): the content in the XMPP `<body>`, every ACL parameter
as a `text-single` field of an XEP-0004 data form (`<x xmlns="jabber:x:data" type="form">`)
whose `<title>` is `spade:x:metadata`; the conversation-id also in the field `_thread_node`.
Contents are JSON objects tagged by `"@type"` (docs/ontology-fipa-agent-management.md).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import secrets
import sys
import uuid
import xml.etree.ElementTree as ET

import slixmpp

DATA = "jabber:x:data"
TITLE = "spade:x:metadata"
MANAGEMENT = "fipa-agent-management"


class PlainAclClient(slixmpp.ClientXMPP):
    """Connects (registering in-band), sends ACL messages and collects the ones it receives.

    `ca_file`: the PEM certificate the server's must chain to (the farm's self-signed one);
    None keeps the system's trust store. Host names are checked: the certificate names the JID
    domain (`localhost`)."""

    def __init__(self, jid: str, password: str, *, ca_file: str | None = None):
        super().__init__(jid, password)
        self.enable_direct_tls = False       # the platform's servers speak STARTTLS on 5222
        if ca_file:
            self.ssl_context.load_verify_locations(cafile=ca_file)
        self.register_plugin("xep_0077")  # in-band registration
        self.register_plugin("xep_0004")
        self.inbox: asyncio.Queue = asyncio.Queue()
        self.started = asyncio.Event()
        self.failure: str | None = None
        self.add_event_handler("register", self._register)
        self.add_event_handler("session_start", self._session_start)
        self.add_event_handler("message", self._message)
        self.add_event_handler("ssl_invalid_chain", self._tls_failed)
        self.add_event_handler("failed_all_auth", self._auth_failed)

    def _tls_failed(self, error) -> None:
        self.failure = f"TLS: the server's certificate does not verify ({error})"
        self.started.set()

    def _auth_failed(self, _event) -> None:
        self.failure = "the server refused to authenticate this account"
        self.started.set()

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

    async def start(self, host: str, port: int, timeout: float = 10.0) -> None:
        self.connect(host=host, port=port)
        await asyncio.wait_for(self.started.wait(), timeout)
        if self.failure:
            raise ConnectionError(self.failure)

    def send_acl(self, to: str, performative: str, content: str, **params: str) -> str:
        """Sends one ACL message; returns its reply-with (made up unless given)."""
        params.setdefault("reply-with", uuid.uuid4().hex)
        self.acl_stanza(to, performative, content, **params).send()
        return params["reply-with"]

    def acl_stanza(self, to: str, performative: str, content: str, **params: str):
        """The `<message>` of one ACL message (the table of the document), not yet sent."""
        params.setdefault("conversation-id", f"conv-{uuid.uuid4().hex}")
        msg = self.make_message(mto=to, mbody=content or " ", mtype="chat")
        form = ET.Element(f"{{{DATA}}}x", {"type": "form"})
        ET.SubElement(form, f"{{{DATA}}}title").text = TITLE
        fields = {"performative": performative, "language": "json", **params,
                  "_thread_node": params["conversation-id"]}
        for name, value in fields.items():
            field = ET.SubElement(form, f"{{{DATA}}}field", {"var": name, "type": "text-single"})
            ET.SubElement(field, f"{{{DATA}}}value").text = value
        msg.append(form)
        return msg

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

    async def request(self, to: str, content: dict | str, **params: str) -> dict:
        """One fipa-request in the agent-management ontology; the reply's parameters."""
        body = content if isinstance(content, str) else json.dumps(content)
        asked = self.send_acl(to, "request", body, ontology=MANAGEMENT,
                              protocol="fipa-request", **params)
        [reply] = await self.replies_to(asked)
        return reply


    async def heartbeat(self, ams: str, period: float = 2.0) -> None:
        """Keeps this agent admitted: the AMS drops agents it has not heard from for its
        heartbeat timeout (10 s by default), so `modify` the AMS entry every `period` seconds
        (run it as a task; cancel it to leave)."""
        me = str(self.boundjid.bare)
        while True:
            await asyncio.sleep(period)
            self.send_acl(ams, "request", json.dumps({"@type": "modify", "description": {
                "@type": "ams-agent-description", "name": me}}), ontology=MANAGEMENT,
                protocol="fipa-request")


def content_of(message: dict):
    return json.loads(message["content"])


async def demonstrate(args) -> int:
    host, _, port = args.server.rpartition(":")
    domain = args.ams.split("@", 1)[1]
    df = args.df or f"df@{domain}"
    with open(args.token_file) as file:
        token = file.read().strip()
    me = f"hand-{uuid.uuid4().hex[:8]}@{domain}"
    client = PlainAclClient(me, secrets.token_urlsafe(18), ca_file=args.ca_file)
    try:
        await client.start(host, int(port))
        steps = [
            (args.ams, {"@type": "register", "description": {
                "@type": "ams-agent-description", "name": me}}, {"X-join-token": token}),
            (df, {"@type": "register", "description": {
                "@type": "df-agent-description", "name": me, "lease-time": 60,
                "services": [{"@type": "service-description", "type": args.service,
                              "name": "hand-written", "protocols": ["fipa-request"]}]}}, {}),
            (df, {"@type": "search", "description": {
                "@type": "df-agent-description",
                "services": [{"@type": "service-description", "type": args.service}]},
                "constraints": {"@type": "search-constraints", "max-results": 5}}, {}),
        ]
        for to, content, params in steps:
            reply = await client.request(to, content, **params)
            print(json.dumps({"to": to, "performative": reply["performative"],
                              "content": content_of(reply)}), flush=True)
            if reply["performative"] != "inform":
                return 1
        return 0
    except (ConnectionError, asyncio.TimeoutError, OSError) as error:
        print(f"acl_client: {str(error) or 'no answer in time'}", file=sys.stderr)
        return 1
    finally:
        client.disconnect()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--server", required=True, help="HOST:PORT of the XMPP server")
    parser.add_argument("--ca-file", help="the farm's certificate (PEM) to verify the server")
    parser.add_argument("--token-file", required=True, help="file holding the join token")
    parser.add_argument("--ams", required=True, help="the AMS's JID, e.g. ams@localhost")
    parser.add_argument("--df", help="the DF's JID (default df@DOMAIN)")
    parser.add_argument("--service", default="hand-written-example")
    return asyncio.run(demonstrate(parser.parse_args()))


if __name__ == "__main__":
    sys.exit(main())
