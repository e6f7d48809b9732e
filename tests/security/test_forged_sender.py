"""Issue 11, item 3: a client that writes someone else's JID in `from` is not believed.

The attack as the issue did it: a stranger's stanza with `from` set to the AMS (deregister a live
agent at the DF) or to the Master (write the Blackboard as the Master). RFC 6120 8.1.2.1: the
server stamps `from` with the account that sent it; Prosody does, and the embedded server
(pyjabber behind magarro.platform.xmpp_server) now does too. Run on both servers.
"""

from __future__ import annotations

import asyncio
import json
import uuid

import pytest

pytestmark = pytest.mark.slow
MANAGEMENT = "fipa-agent-management"


def _forged(client, to: str, sender: str, content: dict, ontology: str = MANAGEMENT) -> str:
    """Sends an ACL request whose stanza says `from=sender`; returns its reply-with."""
    reply_with = uuid.uuid4().hex
    stanza = client.acl_stanza(to, "request", json.dumps(content), ontology=ontology,
                               protocol="fipa-request", **{"reply-with": reply_with})
    stanza["from"] = sender
    assert f'from="{sender}"' in str(stanza)  # the forgery really is on the wire
    client.send_raw(str(stanza))
    return reply_with


async def _live_agent(farm, connect, kind: str):
    """An admitted plain client offering `kind` at the DF."""
    agent = await connect("victim-" + uuid.uuid4().hex[:6])
    me = str(agent.boundjid.bare)
    joined = await agent.request(farm.info.ams, {"@type": "register", "description": {
        "@type": "ams-agent-description", "name": me}}, **{"X-join-token": farm.join_token})
    offered = await agent.request(farm.info.df, {"@type": "register", "description": {
        "@type": "df-agent-description", "name": me, "lease-time": 60,
        "services": [{"@type": "service-description", "type": kind}]}})
    assert (joined["performative"], offered["performative"]) == ("inform", "inform")
    return agent, me


async def _offering(agent, df: str, kind: str) -> list[str]:
    found = await agent.request(df, {"@type": "search", "description": {
        "@type": "df-agent-description",
        "services": [{"@type": "service-description", "type": kind}]}})
    return [item["name"] for item in json.loads(found["content"])["items"]]


async def test_forged_from__stanza_to_another_client__arrives_stamped_with_real_sender(connect):
    # stranger -> victim, from="ams@domain/x": the victim sees the stranger's own full JID
    stranger, victim = await connect(), await connect()
    forged = f"ams@{victim.boundjid.domain}/platform"
    # to the full JID: a bare one is routed only once the victim's presence is processed
    _forged(stranger, str(victim.boundjid.full), forged, {"@type": "get-description"})
    message = await asyncio.wait_for(victim.inbox.get(), 5)
    assert message["sender"] == str(stranger.boundjid.bare)


async def test_forged_from__deregister_live_agent_as_the_ams__refused_and_entry_kept(farm,
                                                                                      connect):
    # stranger: deregister(victim) at the DF, from=AMS -> the DF sees the stranger: refuse
    # unauthorised; the victim still offers its service
    kind = f"forged-{uuid.uuid4().hex[:6]}"
    agent, me = await _live_agent(farm, connect, kind)
    stranger = await connect()
    asked = _forged(stranger, farm.info.df, f"{farm.info.ams}/x", {
        "@type": "deregister", "description": {"@type": "df-agent-description", "name": me}})
    [reply] = await stranger.replies_to(asked)
    assert reply["performative"] == "refuse"
    assert json.loads(reply["content"])["reason"] == "unauthorised"
    assert await _offering(agent, farm.info.df, kind) == [me]


async def test_forged_from__blackboard_write_as_the_master__refused_unauthorised(farm, connect):
    # stranger: bb-create-work at the Blackboard, from=Master -> refused, nothing created
    stranger = await connect()
    work = f"w-{uuid.uuid4().hex[:8]}"
    asked = _forged(stranger, farm.jids["blackboard"], f"{farm.jids['master']}/x", {
        "@type": "bb-create-work", "id-work": work,
        "tasks": [{"@type": "bb-task", "id-task": "t1", "size": 64, "complexity": 1.0}]},
        ontology="magarro-blackboard")
    [reply] = await stranger.replies_to(asked)
    assert reply["performative"] == "refuse"
    assert json.loads(reply["content"])["reason"] == "unauthorised"
    from magarro.ontology.blackboard import BbQuery
    assert (await farm._blackboard.store.query(BbQuery(id_work=work))).total == 0
