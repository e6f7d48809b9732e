"""FipaAgent in one process (SPADE hands messages over as objects): protocols end to end."""

import asyncio
import logging

import pytest

from magarro.ontology.errors import ERROR, Error
from magarro.ontology.language import Ontology, Term, register_ontology, ontology_named
from magarro.platform.acl import AclMessage, Performative as P
from magarro.platform.agent import FipaAgent
from magarro.platform.interaction import Iterate, agree, failure, inform, propose, refuse
from magarro.platform.tracing import TraceRecorder, read_trace


class Ask(Term):
    n: int


class Answer(Term):
    n: int


def _ontology():
    try:
        return ontology_named("test-agent")
    except Exception:
        return register_ontology(Ontology("test-agent", Ask, Answer))


TEST = _ontology()


@pytest.fixture
async def pair(embedded_xmpp, tmp_path):
    trace = tmp_path / "trace.jsonl"
    recorder = TraceRecorder(trace)
    agents = []
    for name in ("init", "resp"):
        jid = embedded_xmpp.unique_jid(name)
        agent = FipaAgent(jid, embedded_xmpp.password_for(jid), port=embedded_xmpp.port,
                          recorder=recorder)
        await agent.start(auto_register=True)
        agents.append(agent)
    yield (*agents, trace)
    for agent in agents:
        await agent.stop()
    recorder.close()


async def test_request__agree_then_inform__done_and_traced(pair):
    # request -> agree -> inform(answer)
    init, resp, trace = pair

    async def handle(incoming):
        async def then():
            return inform(Answer(n=incoming.content.n + 1))
        return agree(then=then)

    resp.serve_requests("test-agent", handle)
    outcome = await init.request(resp.address, Ask(n=1), ontology="test-agent", timeout=5)
    assert outcome.kind == "done" and outcome.agreed and outcome.content == Answer(n=2)
    records = [r for r in read_trace(trace) if r["conversation_id"] == outcome.message.conversation_id]
    assert [(r["event"], r["performative"]) for r in records] == [
        ("send", "request"), ("recv", "request"), ("send", "agree"), ("recv", "agree"),
        ("send", "inform"), ("recv", "inform")]
    assert records[0]["msg_id"] == records[1]["msg_id"]
    assert records[4]["in_reply_to"] == records[0]["reply_with"] != ""


async def test_request__handler_refuses__refused(pair):
    init, resp, _ = pair
    resp.serve_requests("test-agent", lambda i: _value(refuse(Error(reason="no"),
                                                             ontology="magarro-error")))
    outcome = await init.request(resp.address, Ask(n=1), ontology="test-agent", timeout=5)
    assert outcome.kind == "refused" and outcome.content == Error(reason="no")


async def test_request__undecodable_content__not_understood_names_problem(pair):
    init, resp, _ = pair
    resp.serve_requests("test-agent", lambda i: _value(inform()))
    outcome = await init.request(resp.address, '{"@type":"ask","n":"x"}',
                                 ontology="test-agent", timeout=5)
    assert outcome.kind == "not-understood"
    assert "Expected `int`, got `str` - at `$.n`" in outcome.content.reason


async def test_request__nobody_serves_it__catch_all_not_understood(pair):
    init, resp, _ = pair
    outcome = await init.request(resp.address, Ask(n=1), ontology="test-agent", timeout=5)
    assert outcome.kind == "not-understood" and "serves no fipa-request" in outcome.reason


async def test_request__silent_responder__timed_out(pair):
    init, resp, _ = pair
    never = asyncio.Event()

    async def handle(incoming):
        await never.wait()

    resp.serve_requests("test-agent", handle)
    outcome = await init.request(resp.address, Ask(n=1), ontology="test-agent", timeout=0.3)
    assert outcome.kind == "timed-out"
    never.set()


async def test_query__query_ref__inform(pair):
    init, resp, _ = pair
    resp.serve_queries("test-agent", lambda i: _value(inform(Answer(n=i.content.n * 2))))
    outcome = await init.query(resp.address, Ask(n=21), ontology="test-agent", timeout=5)
    assert outcome.ok and outcome.content == Answer(n=42)


async def test_contract_net__propose_accept_inform(pair):
    # cfp -> propose -> accept -> inform
    init, resp, _ = pair
    resp.serve_contract_net("test-agent", lambda i: _value(propose(Answer(n=7))),
                            lambda i: _value(inform(Answer(n=8))))
    outcome = await init.contract_net([resp.address], Ask(n=1), ontology="test-agent",
                                      evaluate=lambda ps: [p.sender for p in ps],
                                      deadline=3, result_timeout=3)
    assert outcome.accepted == (resp.address,)
    assert outcome.results[resp.address].content == Answer(n=8)


async def test_contract_net__propose_then_fail__failure_reported(pair):
    init, resp, _ = pair
    resp.serve_contract_net("test-agent", lambda i: _value(propose(Answer(n=7))),
                            lambda i: _value(failure(Error(reason="crashed"),
                                                     ontology="magarro-error")))
    outcome = await init.contract_net([resp.address], Ask(n=1), ontology="test-agent",
                                      evaluate=lambda ps: [p.sender for p in ps],
                                      deadline=3, result_timeout=3)
    assert resp.address in outcome.failures and not outcome.results


async def test_contract_net__accept_with_own_content__responder_gets_it_result_reported_early(pair):
    # cfp -> propose -> accept(Ask 42, chosen by the initiator) -> inform; on_result sees it
    init, resp, _ = pair
    resp.serve_contract_net("test-agent", lambda i: _value(propose(Answer(n=7))),
                            lambda i: _value(inform(Answer(n=i.content.n + 1))))
    seen = []
    outcome = await init.contract_net([resp.address], Ask(n=1), ontology="test-agent",
                                      evaluate=lambda ps: {p.sender: Ask(n=42) for p in ps},
                                      on_result=seen.append, deadline=3, result_timeout=3)
    assert outcome.results[resp.address].content == Answer(n=43)
    assert [i.content for i in seen] == [Answer(n=43)]


async def test_contract_net__cfp_handler_raises__refused_not_out_of_sequence(pair):
    # cfp -> (handler bug) -> refuse: failure is not a legal answer to a cfp
    init, resp, _ = pair

    async def broken(incoming):
        raise RuntimeError("bug in the bidder")

    resp.serve_contract_net("test-agent", broken, lambda i: _value(inform(Answer(n=8))))
    outcome = await init.contract_net([resp.address], Ask(n=1), ontology="test-agent",
                                      evaluate=lambda ps: [p.sender for p in ps],
                                      deadline=3, result_timeout=3)
    assert outcome.refused == (resp.address,) and not outcome.silent


async def test_iterated_contract_net__two_rounds(pair):
    init, resp, _ = pair
    resp.serve_contract_net("test-agent", lambda i: _value(propose(Answer(n=i.content.n))),
                            lambda i: _value(inform()), iterated=True)
    seen = []

    def evaluate(proposals):
        seen.append(proposals[0].content.n)
        return Iterate(Ask(n=2)) if len(seen) == 1 else [proposals[0].sender]

    outcome = await init.contract_net([resp.address], Ask(n=1), ontology="test-agent",
                                      evaluate=evaluate, iterated=True, deadline=3)
    assert seen == [1, 2] and outcome.rounds == 2 and resp.address in outcome.results


async def test_subscribe__notified_then_cancelled(pair):
    init, resp, _ = pair
    subscriptions = []

    async def on_subscribe(incoming, subscription):
        subscriptions.append(subscription)
        return agree()

    resp.serve_subscriptions("test-agent", on_subscribe)
    got = []
    handle = await init.subscribe(resp.address, Ask(n=1), ontology="test-agent",
                                  on_inform=lambda i: got.append(i.content), timeout=3)
    assert handle.active
    assert await subscriptions[0].notify(Answer(n=5))
    for _ in range(50):
        if got:
            break
        await asyncio.sleep(0.02)
    assert got == [Answer(n=5)]
    outcome = await handle.cancel(timeout=3)
    assert outcome.kind == "cancelled" and not subscriptions[0].active
    assert not await subscriptions[0].notify(Answer(n=6))


async def test_reused_conversation_id__not_understood(pair):
    init, resp, _ = pair
    resp.serve_requests("test-agent", lambda i: _value(inform()))
    init.serve_requests("other", lambda i: _value(inform()))  # keeps init's catch-all honest
    msg = AclMessage(performative=P.REQUEST, receivers=(resp.address,),
                     content=TEST.encode(Ask(n=1)), ontology="test-agent",
                     protocol="fipa-request", conversation_id="c-fixed", reply_with="w1")
    received = []
    original = init.dispatch

    def spy(spade_msg):
        received.append(spade_msg)
        return original(spade_msg)

    init.dispatch = spy
    await init.send_acl(msg)
    await init.send_acl(msg.replace(reply_with="w2"))
    for _ in range(50):
        if len(received) >= 2:
            break
        await asyncio.sleep(0.02)
    performatives = sorted(m.get_metadata("performative") for m in received)
    assert performatives == ["inform", "not-understood"]
    reason = next(ERROR.decode(m.body).reason for m in received
                  if m.get_metadata("performative") == "not-understood")
    assert "already in use" in reason


async def test_log_lines_follow_conversation(pair, caplog):
    init, resp, _ = pair
    resp.serve_requests("test-agent", lambda i: _value(inform()))
    with caplog.at_level(logging.INFO, logger="magarro.agent"):
        outcome = await init.request(resp.address, Ask(n=1), ontology="test-agent", timeout=5)
    conv = outcome.message.conversation_id[:8]
    lines = [r.getMessage() for r in caplog.records if f"conv={conv}" in r.getMessage()]
    assert any("role=initiator REQUESTED -> DONE inform" in line for line in lines)
    assert any("role=responder START -> REQUESTED request" in line for line in lines)


async def _value(value):
    return value
