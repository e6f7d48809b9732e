"""Must show: a client written only from docs/acl-over-xmpp.md (its example client,
docs/examples/acl_client.py: plain slixmpp, no magarro import), admitted with the join token,
registers a service with the DF, finds it again by search, and gets not-understood naming the
problem for malformed content. The DF runs in a `magarro up` process."""

from __future__ import annotations

import asyncio
import json
import sys
import uuid
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "docs" / "examples"))
from acl_client import PlainAclClient, content_of  # noqa: E402 (the documented example)

pytestmark = pytest.mark.slow

MANAGEMENT = "fipa-agent-management"


@pytest.fixture
async def plain(platform):
    jid = platform.endpoint.unique_jid("plain")
    client = PlainAclClient(jid, uuid.uuid4().hex, ca_file=str(platform.endpoint.certificate))
    await client.start(platform.endpoint.domain, platform.endpoint.port)
    joined = await client.request(platform.ams, {"@type": "register", "description": {
        "@type": "ams-agent-description", "name": jid}}, **{"X-join-token": platform.token})
    assert joined["performative"] == "inform"
    beating = asyncio.ensure_future(client.heartbeat(platform.ams, period=0.5))
    yield client
    beating.cancel()
    client.disconnect()


def _request(client, df, content: dict | str, conversation: str) -> str:
    body = content if isinstance(content, str) else json.dumps(content)
    return client.send_acl(df, "request", body, ontology=MANAGEMENT, protocol="fipa-request",
                           **{"conversation-id": conversation})


async def test_plain_slixmpp_client__registers_then_searches__replies_match_its_ids(platform,
                                                                                     plain):
    kind = f"plain-{uuid.uuid4().hex[:6]}"
    me = plain.boundjid.bare
    register = {"@type": "register", "description": {
        "@type": "df-agent-description", "name": me, "lease-time": 30,
        "services": [{"@type": "service-description", "type": kind, "name": "hand-written",
                      "protocols": ["fipa-request"]}]}}
    conversation = f"conv-{uuid.uuid4().hex}"
    asked = _request(plain, platform.df, register, conversation)
    [done] = await plain.replies_to(asked)
    assert (done["performative"], done["in-reply-to"], done["conversation-id"]) == \
        ("inform", asked, conversation)
    assert content_of(done)["@type"] == "done"

    search = {"@type": "search",
              "description": {"@type": "df-agent-description",
                              "services": [{"@type": "service-description", "type": kind}]},
              "constraints": {"@type": "search-constraints", "max-results": 5}}
    conversation = f"conv-{uuid.uuid4().hex}"
    asked = _request(plain, platform.df, search, conversation)
    [found] = await plain.replies_to(asked)
    assert (found["performative"], found["in-reply-to"], found["conversation-id"]) == \
        ("inform", asked, conversation)
    result = content_of(found)
    assert result["@type"] == "result"
    assert [item["name"] for item in result["items"]] == [me]
    assert result["items"][0]["services"][0]["name"] == "hand-written"


@pytest.mark.parametrize("body, problem", [
    ('{"@type":"register","description":{"@type":"df-agent-description","lease-time":"soon"}}',
     "lease-time"),
    ("this is not json", "not valid JSON"),
])
async def test_plain_slixmpp_client__malformed_content__not_understood_names_problem(
        platform, plain, body, problem):
    conversation = f"conv-{uuid.uuid4().hex}"
    asked = _request(plain, platform.df, body, conversation)
    [reply] = await plain.replies_to(asked)
    assert (reply["performative"], reply["in-reply-to"], reply["conversation-id"]) == \
        ("not-understood", asked, conversation)
    assert problem in content_of(reply)["reason"]
