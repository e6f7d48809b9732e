"""Protocol conformance over real XMPP between two OS processes: the role under test is a
FipaAgent here, the counterpart a scripted, misbehaving agent in another process."""

import asyncio
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from magarro.ontology.errors import ERROR
from magarro.ontology.language import Ontology, Term, ontology_named, register_ontology
from magarro.platform.agent import FipaAgent
from magarro.platform.interaction import inform, propose

# On Prosody: the embedded pyjabber of magarro.platform.xmpp_server (as of this commit) accepts
# messages but delivers none, even to full JIDs (reported to the lead); switch to `xmpp` (both
# servers) once it does.
pytestmark = [pytest.mark.slow, pytest.mark.prosody]
PEER = Path(__file__).with_name("scripted_peer.py")


class Ask(Term):
    n: int


class Answer(Term):
    n: int


try:
    ontology_named("test-conformance")
except Exception:
    register_ontology(Ontology("test-conformance", Ask, Answer))


async def _records(out: Path, count: int, timeout: float = 10.0) -> list[dict]:
    for _ in range(int(timeout / 0.05)):
        lines = out.read_text().splitlines() if out.exists() else []
        lines = [line for line in lines if '"sent"' not in line[:10]]  # what it received
        if len(lines) >= count:
            return [json.loads(line) for line in lines]
        await asyncio.sleep(0.05)
    raise AssertionError(f"peer wrote {len(lines)} of {count} records: {lines}")


@pytest.fixture
async def start_peer(prosody_xmpp, tmp_path):
    embedded_xmpp = prosody_xmpp
    processes = []

    async def start(mode: str, script: list | None = None):
        jid = embedded_xmpp.unique_jid(f"peer-{mode}")
        out = tmp_path / f"{mode}.jsonl"
        argv = [sys.executable, str(PEER), jid, embedded_xmpp.password_for(jid),
                str(embedded_xmpp.port), mode, str(out)]
        if script is not None:
            (tmp_path / "script.json").write_text(json.dumps(script))
            argv.append(str(tmp_path / "script.json"))
        processes.append(subprocess.Popen(argv, start_new_session=True,
                                          stdout=subprocess.DEVNULL, stderr=open(tmp_path / f"{mode}.err", "w")))
        await _records(out, 1, timeout=20)
        return jid, out

    yield start
    for process in processes:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait(5)


@pytest.fixture
async def agent(prosody_xmpp):
    embedded_xmpp = prosody_xmpp
    jid = embedded_xmpp.unique_jid("tested")
    agent = FipaAgent(jid, embedded_xmpp.password_for(jid), port=embedded_xmpp.port)
    await agent.start(auto_register=True)
    yield agent
    await agent.stop()


# -- initiator under test -------------------------------------------------------------------

async def test_request_initiator__responder_refuses__refused(agent, start_peer):
    # request -> refuse
    peer, _ = await start_peer("refuse")
    outcome = await agent.request(peer, Ask(n=1), ontology="test-conformance", timeout=5)
    assert outcome.kind == "refused"


async def test_request_initiator__responder_not_understood__not_understood(agent, start_peer):
    peer, _ = await start_peer("not-understood")
    outcome = await agent.request(peer, Ask(n=1), ontology="test-conformance", timeout=5)
    assert outcome.kind == "not-understood"


async def test_request_initiator__propose_out_of_sequence__answered_then_times_out(
        agent, start_peer):
    # request -> propose (out of sequence: not-understood back) -> silence --> timed out
    peer, out = await start_peer("out-of-sequence")
    outcome = await agent.request(peer, Ask(n=1), ontology="test-conformance", timeout=1.0)
    assert outcome.kind == "timed-out"
    records = await _records(out, 3)
    assert records[2]["performative"] == "not-understood"
    assert "out of sequence" in ERROR.decode(records[2]["content"]).reason


async def test_request_initiator__silent_past_reply_by__timed_out(agent, start_peer):
    peer, _ = await start_peer("silent")
    outcome = await agent.request(peer, Ask(n=1), ontology="test-conformance", timeout=0.5)
    assert outcome.kind == "timed-out"


async def test_request_initiator__undecodable_inform__not_understood_names_problem(
        agent, start_peer):
    peer, out = await start_peer("undecodable")
    outcome = await agent.request(peer, Ask(n=1), ontology="test-conformance", timeout=5)
    assert outcome.kind == "not-understood" and "not valid JSON" in outcome.reason
    records = await _records(out, 3)
    assert records[2]["performative"] == "not-understood"


async def test_request_initiator__reply_to_other_message__out_of_sequence(agent, start_peer):
    peer, out = await start_peer("wrong-in-reply-to")
    outcome = await agent.request(peer, Ask(n=1), ontology="test-conformance", timeout=1.0)
    assert outcome.kind == "timed-out"
    records = await _records(out, 3)
    assert "does not answer" in ERROR.decode(records[2]["content"]).reason


async def test_contract_net_initiator__propose_then_fail__failure(agent, start_peer):
    # cfp -> propose -> accept -> failure
    peer, _ = await start_peer("propose-then-fail")
    outcome = await agent.contract_net([peer], Ask(n=1), ontology="test-conformance",
                                       evaluate=lambda ps: [p.sender for p in ps],
                                       deadline=3, result_timeout=3)
    assert outcome.accepted == (peer,) and peer in outcome.failures


async def test_contract_net_initiator__late_propose__silent_and_rejected_out_of_sequence(
        agent, start_peer):
    # cfp(reply-by 0.4 s) -> (1 s) propose --> responder silent, its propose not-understood
    late, out = await start_peer("propose-late")
    on_time, _ = await start_peer("propose-then-fail")
    outcome = await agent.contract_net([late, on_time], Ask(n=1), ontology="test-conformance",
                                       evaluate=lambda ps: [], deadline=0.4, result_timeout=1)
    assert outcome.silent == (late,) and set(outcome.proposals) == {on_time}
    records = await _records(out, 3)
    assert records[2]["performative"] == "not-understood"


# -- responder under test -------------------------------------------------------------------

def _msg(to, performative, **fields):
    return {"to": [to], "performative": performative, "ontology": "test-conformance",
            "protocol": fields.pop("protocol", "fipa-request"), **fields}


async def test_request_responder__reused_conversation_id_and_undecodable__not_understood(
        agent, start_peer):
    agent.serve_requests("test-conformance", lambda i: _value(inform(Answer(n=i.content.n))))
    script = [
        _msg(agent.address, "request", content='{"@type":"ask","n":1}', conversation_id="c1",
             reply_with="a"),
        _msg(agent.address, "request", content='{"@type":"ask","n":1}', conversation_id="c1",
             reply_with="b"),
        _msg(agent.address, "request", content='{"@type":"ask","n":"one"}',
             conversation_id="c2", reply_with="c"),
        _msg(agent.address, "request", content='{"@type":"ask","n":1}',
             conversation_id="c3", ontology="nope", reply_with="d"),
    ]
    _, out = await start_peer("send", script)
    records = (await _records(out, 5))[1:]
    by_reply = {r["in_reply_to"]: r for r in records}
    assert by_reply["a"]["performative"] == "inform"
    reasons = {k: ERROR.decode(by_reply[k]["content"]).reason for k in "bcd"}
    assert "already in use" in reasons["b"]
    assert "Expected `int`, got `str` - at `$.n`" in reasons["c"]
    assert "unknown ontology 'nope'" in reasons["d"]


async def test_contract_net_responder__accept_without_cfp__not_understood(agent, start_peer):
    agent.serve_contract_net("test-conformance", lambda i: _value(propose(Answer(n=1))),
                             lambda i: _value(inform()))
    script = [_msg(agent.address, "accept-proposal", protocol="fipa-contract-net",
                   conversation_id="c9", reply_with="z")]
    _, out = await start_peer("send", script)
    records = await _records(out, 2)
    assert records[1]["performative"] == "not-understood"
    assert "opens no fipa-contract-net" in ERROR.decode(records[1]["content"]).reason


async def test_agent__plain_chat_message__not_understood(agent, start_peer):
    # a message with no ACL metadata at all (a person's chat client)
    script = [{"to": [agent.address], "performative": "inform", "content": "hello"}]
    _, out = await start_peer("send", script)
    records = await _records(out, 2)
    assert records[1]["performative"] == "not-understood"


async def _value(value):
    return value
