"""Issue 11, item 2: a stranger cannot join as a render agent and put pixels into an image.

The attack as the issue did it: register an account in-band (still open: an account is only an
address), then offer `render` at the DF, so that the Master's auctions include it. Now the AMS
admits only agents that present the farm's join token, and the DF, the Master, the Blackboard
and the Repository act only for admitted agents: the stranger's `render` registration is refused
`unauthorised`, the Master never sees it, and its work-requests and Blackboard writes are refused.
An admitted agent doing the same is accepted (the control). Run on both servers.
"""

from __future__ import annotations

import json

import pytest

pytestmark = pytest.mark.slow


def _render_offer(me: str) -> dict:
    return {"@type": "register", "description": {
        "@type": "df-agent-description", "name": me, "lease-time": 60,
        "services": [{"@type": "service-description", "type": "render",
                      "protocols": ["fipa-contract-net"]}]}}


def _ams_register(me: str) -> dict:
    return {"@type": "register", "description": {"@type": "ams-agent-description", "name": me}}


def _reason(reply: dict) -> str:
    return json.loads(reply["content"])["reason"]


async def test_stranger__registers_render_at_the_df__refused_and_never_auctioned(farm, connect):
    # stranger: DF register(render) -> refuse unauthorised; Master.render_agents() without it
    stranger = await connect()
    me = str(stranger.boundjid.bare)
    reply = await stranger.request(farm.info.df, _render_offer(me))
    assert (reply["performative"], _reason(reply)) == ("refuse", "unauthorised")
    assert "join token" in json.loads(reply["content"])["detail"]
    master = farm._master
    assert me not in await master.render_agents()


@pytest.mark.parametrize("token", [None, "a-guess-" + "x" * 40])
async def test_stranger__registers_with_the_ams_without_the_token__refused(farm, connect, token):
    # stranger: AMS register (no token / a wrong one) -> refuse unauthorised; still not admitted
    stranger = await connect()
    me = str(stranger.boundjid.bare)
    params = {"X-join-token": token} if token else {}
    reply = await stranger.request(farm.info.ams, _ams_register(me), **params)
    assert (reply["performative"], _reason(reply)) == ("refuse", "unauthorised")
    assert not farm.platform.ams.admitted(me)
    offer = await stranger.request(farm.info.df, _render_offer(me))
    assert offer["performative"] == "refuse"


async def test_admitted_agent__registers_render_with_the_token__offered_and_auctioned(farm,
                                                                                      connect):
    # agent: AMS register + X-join-token -> inform; DF register(render) -> inform; the Master
    # lists it (the control: the refusals above are admission, not a broken DF)
    agent = await connect()
    me = str(agent.boundjid.bare)
    joined = await agent.request(farm.info.ams, _ams_register(me),
                                 **{"X-join-token": farm.join_token})
    offered = await agent.request(farm.info.df, _render_offer(me))
    assert (joined["performative"], offered["performative"]) == ("inform", "inform")
    master = farm._master
    assert me in await master.render_agents()
    await agent.request(farm.info.df, {"@type": "deregister", "description": {
        "@type": "df-agent-description", "name": me}})


async def test_stranger__sends_the_master_a_work_and_writes_the_blackboard__both_refused(
        farm, connect):
    # stranger: work-request to the Master -> refuse; bb-write-estimate -> refuse unauthorised
    stranger = await connect()
    work = {"@type": "work-request", "work-id": "w-stranger", "scene": {
        "@type": "blob-ref", "url": "http://127.0.0.1:1/blobs/" + "0" * 64,
        "sha256": "0" * 64, "size": 1}}
    asked = stranger.send_acl(farm.jids["master"], "request", json.dumps(work),
                              ontology="magarro-rendering", protocol="fipa-request")
    [reply] = await stranger.replies_to(asked)
    assert reply["performative"] == "refuse"
    assert "not admitted" in reply["content"]
    estimate = {"@type": "bb-write-estimate", "id-work": "w-x", "id-task": "t1", "t-est": 1.0}
    asked = stranger.send_acl(farm.jids["blackboard"], "request", json.dumps(estimate),
                              ontology="magarro-blackboard", protocol="fipa-request")
    [reply] = await stranger.replies_to(asked)
    assert (reply["performative"], _reason(reply)) == ("refuse", "unauthorised")
