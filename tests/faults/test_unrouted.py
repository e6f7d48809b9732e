"""Issue 11, item 15: a message in a protocol an agent does not serve is answered
not-understood with the reason, and background behaviours (the DF's lease sweeper, the AMS's
liveness sweeper) take no messages: before, these messages fell into their mailboxes, which
nothing read and which grew without bound. A real AMS and DF on the session's server."""

from __future__ import annotations

import time

import pytest

from magarro.ontology.agent_management import (
    AGENT_MANAGEMENT, AmsAgentDescription, DfAgentDescription, Search,
)
from magarro.ontology.errors import ERROR_ONTOLOGY, ERROR
from magarro.ontology.rendering import ONTOLOGY_NAME as RENDERING, CallForBids, OpenTask
from magarro.platform.acl import AclMessage, Performative as P, new_id
from magarro.platform.agent import FipaAgent
from magarro.platform.ams import AmsAgent
from magarro.platform.df import DfAgent

ONTOLOGY = AGENT_MANAGEMENT.name


@pytest.fixture
async def directory(embedded_xmpp):
    df = DfAgent(embedded_xmpp.unique_jid("df"), "pw", port=embedded_xmpp.port, recorder=None)
    ams = AmsAgent(embedded_xmpp.unique_jid("ams"), "pw", port=embedded_xmpp.port, df=df.address,
                   recorder=None)
    client = FipaAgent(embedded_xmpp.unique_jid("stranger"), "pw", port=embedded_xmpp.port,
                       recorder=None)
    for agent in (df, ams, client):
        await agent.start(auto_register=True)
    yield ams, df, client
    for agent in (client, ams, df):
        await agent.stop()


def _background_mailboxes(agent) -> int:
    """Messages waiting in behaviours that have no template (sweepers, heartbeats)."""
    return sum(b.mailbox_size() for b in agent.behaviours
               if b.template is None and b is not agent.catch_all)


async def _raw_exchange(client: FipaAgent, msg: AclMessage, timeout: float = 5.0):
    """Sends `msg` as it is and returns the first answer in its conversation (or None)."""
    async def run(conv):
        await client.send_acl(msg)
        envelope = await conv.next_envelope(time.monotonic() + timeout)
        return envelope.acl if envelope else None

    return await client._initiate(run, msg.conversation_id)


async def test_df__cfp__answered_not_understood_and_the_sweeper_takes_nothing(directory):
    # cfp -> DF (which serves no contract net) --> not-understood, naming what it serves not
    ams, df, client = directory
    outcome = await client.contract_net(
        [df.address], CallForBids(work_id="w-1", tasks=(OpenTask(task_id="1", complexity=0.5),)),
        ontology=RENDERING, deadline=5.0, evaluate=lambda proposals: [])
    assert outcome.not_understood == (df.address,)
    assert _background_mailboxes(df) == 0


async def test_ams__query_ref__answered_not_understood(directory):
    ams, df, client = directory
    started = time.monotonic()
    outcome = await client.query(ams.address, Search(description=AmsAgentDescription()),
                                 ontology=ONTOLOGY, timeout=5.0)
    assert outcome.kind == "not-understood" and time.monotonic() - started < 2
    assert f"{ams.address} serves no fipa-query query-ref" in outcome.reason
    assert _background_mailboxes(ams) == 0


@pytest.mark.parametrize("to", ["ams", "df"])
async def test_request_without_protocol__answered_not_understood(directory, to):
    ams, df, client = directory
    target = {"ams": ams, "df": df}[to]
    msg = AclMessage(performative=P.REQUEST, sender=client.address, receivers=(target.address,),
                     content=AGENT_MANAGEMENT.encode(Search(description=DfAgentDescription())),
                     ontology=ONTOLOGY, protocol="", conversation_id=new_id("c-"),
                     reply_with=new_id("w-"))
    answer = await _raw_exchange(client, msg)
    assert answer is not None and answer.performative is P.NOT_UNDERSTOOD
    assert answer.ontology == ERROR_ONTOLOGY
    assert "protocol-less request" in ERROR.decode(answer.content).reason
    assert answer.in_reply_to == msg.reply_with
    assert _background_mailboxes(target) == 0
