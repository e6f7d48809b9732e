"""Conversation objects without XMPP: fed messages and clock values, they say what to send."""

import json

import pytest

from magarro.ontology.language import ContentError
from magarro.platform.acl import AclError, AclMessage, Performative as P
from magarro.platform.interaction import Iterate
from magarro.platform.protocols.contract_net_initiator import ContractNetInitiator
from magarro.platform.protocols.conversation import (
    Agreed, Ended, Notified, ProposalsDue, ResultIn, utc_at,
)
from magarro.platform.protocols.dialogue import DialogueInitiator
from magarro.platform.protocols.responder import Admitted, ResponderSessions

T0 = 1_000_000.0
ME, PEER = "init@x", "resp@x"


def decode(msg):
    if not msg.content:
        return None
    try:
        return json.loads(msg.content)
    except ValueError as error:
        raise ContentError(f"not JSON: {error}") from None


def opening(performative=P.REQUEST, protocol="fipa-request", timeout=10.0):
    return AclMessage(performative=performative, sender=ME, receivers=(PEER,), content='{"n":1}',
                      ontology="t", protocol=protocol, conversation_id="c-1", reply_with="w-1",
                      reply_by=utc_at(T0 + timeout))


def answer(to, performative, content="", sender=PEER, **changes):
    return to.reply(performative, sender=sender, content=content).replace(**changes)


def kinds(actions):
    return [type(e).__name__ for e in actions.events]


# -- fipa-request / fipa-query -------------------------------------------------------------

def test_request_initiator__agree_then_inform__done_with_content():
    conv = DialogueInitiator(opening(), decode=decode)
    sent = conv.start()
    assert [m.performative for m in sent.send] == [P.REQUEST]
    agreed = conv.on_message(answer(sent.send[0], P.AGREE), T0 + 1)
    assert kinds(agreed) == ["Agreed"] and not agreed.send
    done = conv.on_message(answer(sent.send[0], P.INFORM, '{"n":2}'), T0 + 2)
    assert done.ended.outcome.kind == "done" and done.ended.outcome.content == {"n": 2}
    assert conv.outcome.agreed and conv.wake_at is None


def test_request_initiator__no_answer__timed_out_only_at_reply_by():
    conv = DialogueInitiator(opening(timeout=5.0), decode=decode)
    conv.start()
    assert conv.wake_at == T0 + 5.0
    assert conv.on_timeout(T0 + 4.9).events == ()
    ended = conv.on_timeout(T0 + 5.0).ended
    assert ended.outcome.kind == "timed-out" and conv.session.state == "TIMED_OUT"


def test_request_initiator__agree_by__silent_peer_ends_before_result_deadline():
    conv = DialogueInitiator(opening(timeout=60.0), decode=decode, agree_by=T0 + 2)
    conv.start()
    assert conv.wake_at == T0 + 2
    assert "not taking part" in conv.on_timeout(T0 + 2).ended.outcome.reason
    # once agreed, the result deadline counts instead
    conv = DialogueInitiator(opening(timeout=60.0), decode=decode, agree_by=T0 + 2)
    request = conv.start().send[0]
    conv.on_message(answer(request, P.AGREE), T0 + 1)
    assert conv.wake_at == T0 + 60.0 and conv.on_timeout(T0 + 3).events == ()


def test_request_initiator__out_of_sequence__not_understood_and_state_kept():
    conv = DialogueInitiator(opening(), decode=decode)
    request = conv.start().send[0]
    wrong = conv.on_message(answer(request, P.PROPOSE), T0 + 1)
    assert [m.performative for m in wrong.send] == [P.NOT_UNDERSTOOD]
    assert "out of sequence" in wrong.send[0].content and conv.session.state == "REQUESTED"
    assert not wrong.log[0][0]  # logged as a warning
    stranger = conv.on_message(answer(request, P.INFORM, sender="other@x"), T0 + 1)
    assert "not a party" in stranger.send[0].content
    wrong_link = conv.on_message(answer(request, P.INFORM, in_reply_to="w-other"), T0 + 1)
    assert "does not answer" in wrong_link.send[0].content
    assert conv.on_message(answer(request, P.INFORM), T0 + 1).ended.outcome.ok


def test_request_initiator__undecodable_result__not_understood_ends_it():
    conv = DialogueInitiator(opening(), decode=decode)
    request = conv.start().send[0]
    actions = conv.on_message(answer(request, P.INFORM, "{nope"), T0 + 1)
    assert [m.performative for m in actions.send] == [P.NOT_UNDERSTOOD]
    assert actions.ended.outcome.kind == "not-understood"


def test_request_initiator__late_reply__refused_as_out_of_sequence():
    conv = DialogueInitiator(opening(timeout=5.0), decode=decode)
    request = conv.start().send[0]
    late = conv.on_message(answer(request, P.INFORM), T0 + 6)
    assert "late" in late.send[0].content and conv.outcome is None


def test_query_initiator__refuse__refused_with_reason():
    conv = DialogueInitiator(opening(P.QUERY_REF, "fipa-query"), decode=decode)
    query = conv.start().send[0]
    ended = conv.on_message(answer(query, P.REFUSE, '{"reason":"no"}'), T0 + 1).ended
    assert ended.outcome.kind == "refused"


def test_query_initiator__cancel_is_no_move_of_fipa_query():
    conv = DialogueInitiator(opening(P.QUERY_IF, "fipa-query"), decode=decode)
    conv.start()
    with pytest.raises(AclError, match="cannot be sent"):
        conv.cancel(T0 + 1, 5.0)


# -- fipa-subscribe -----------------------------------------------------------------------

def test_subscribe_initiator__agree_notify_cancel__cancelled_and_no_deadline_meanwhile():
    conv = DialogueInitiator(opening(P.SUBSCRIBE, "fipa-subscribe"), decode=decode)
    sub = conv.start().send[0]
    assert isinstance(conv.on_message(answer(sub, P.AGREE), T0 + 1).events[0], Agreed)
    assert conv.active and conv.wake_at is None
    note = conv.on_message(answer(sub, P.INFORM, '{"n":5}'), T0 + 100)
    assert isinstance(note.events[0], Notified) and note.events[0].incoming.content == {"n": 5}
    cancel = conv.cancel(T0 + 101, 3.0)
    assert cancel.send[0].performative is P.CANCEL and conv.wake_at == T0 + 104
    ended = conv.on_message(answer(cancel.send[0], P.INFORM), T0 + 102).ended
    assert ended.outcome.kind == "cancelled" and not conv.active


def test_subscribe_initiator__first_inform_agrees_implicitly():
    conv = DialogueInitiator(opening(P.SUBSCRIBE, "fipa-subscribe"), decode=decode)
    sub = conv.start().send[0]
    assert kinds(conv.on_message(answer(sub, P.INFORM, '{"n":1}'), T0 + 1)) == ["Notified"]
    assert conv.active and conv.wake_at is None


def test_subscribe_initiator__cancel_unanswered__timed_out():
    conv = DialogueInitiator(opening(P.SUBSCRIBE, "fipa-subscribe"), decode=decode)
    sub = conv.start().send[0]
    conv.on_message(answer(sub, P.AGREE), T0 + 1)
    conv.cancel(T0 + 2, 1.0)
    assert conv.on_timeout(T0 + 3).ended.outcome.kind == "timed-out"


# -- fipa-contract-net --------------------------------------------------------------------

def cnet(responders=("a@x", "b@x", "c@x"), **kw):
    options = dict(deadline=5.0, result_timeout=20.0)
    options.update(kw)
    return ContractNetInitiator(sender=ME, responders=responders, conversation_id="c-9",
                                ontology="t", decode=decode, encode=json.dumps, **options)


def cfp_to(actions, who):
    return next(m for m in actions.send if m.receivers == (who,))


def test_contract_net__propose_refuse_silent__decision_then_results():
    conv = cnet()
    start = conv.start({"task": 1}, T0)
    assert [m.performative for m in start.send] == [P.CFP] * 3
    assert len({m.reply_with for m in start.send}) == 3 and conv.wake_at == T0 + 5.0
    assert conv.on_message(answer(cfp_to(start, "a@x"), P.PROPOSE, "2", "a@x"), T0 + 1).events == ()
    assert conv.on_message(answer(cfp_to(start, "b@x"), P.REFUSE, "", "b@x"), T0 + 1).events == ()
    due = conv.on_timeout(T0 + 5.0)
    assert isinstance(due.events[0], ProposalsDue) and [p.sender for p in due.events[0].proposals] == ["a@x"]
    assert conv.wake_at is None  # nothing to wait for while the initiator decides
    awards = conv.decide({"a@x": {"task": 1, "to": "a"}}, T0 + 6)
    (accept,) = awards.send
    assert accept.performative is P.ACCEPT_PROPOSAL and json.loads(accept.content)["to"] == "a"
    assert conv.wake_at == T0 + 26
    done = conv.on_message(answer(accept, P.INFORM, '{"ok":true}', "a@x"), T0 + 10)
    assert isinstance(done.events[0], ResultIn) and isinstance(done.events[1], Ended)
    outcome = conv.outcome
    assert outcome.accepted == ("a@x",) and outcome.refused == ("b@x",)
    assert outcome.silent == ("c@x",) and "a@x" in outcome.results and outcome.unfinished == ()


def test_contract_net__all_answer__decision_due_before_deadline_and_rejects_sent():
    conv = cnet(("a@x", "b@x"))
    start = conv.start("x", T0)
    conv.on_message(answer(cfp_to(start, "a@x"), P.PROPOSE, "1", "a@x"), T0 + 1)
    due = conv.on_message(answer(cfp_to(start, "b@x"), P.PROPOSE, "2", "b@x"), T0 + 1)
    assert kinds(due) == ["ProposalsDue"]
    sent = conv.decide(["b@x"], T0 + 1)
    assert sorted((m.receivers[0], m.performative) for m in sent.send) == [
        ("a@x", P.REJECT_PROPOSAL), ("b@x", P.ACCEPT_PROPOSAL)]


def test_contract_net__reply_routed_by_in_reply_to__wrong_link_not_understood():
    conv = cnet(("a@x", "b@x"))
    start = conv.start("x", T0)
    wrong = answer(cfp_to(start, "a@x"), P.PROPOSE, "1", "b@x")  # b answers a's cfp
    assert "answers nothing sent to b@x" in conv.on_message(wrong, T0 + 1).send[0].content
    outsider = answer(cfp_to(start, "a@x"), P.PROPOSE, "1", "z@x")
    assert "not a responder" in conv.on_message(outsider, T0 + 1).send[0].content
    assert conv.waiting == {"a@x", "b@x"}


def test_contract_net__late_propose_after_timeout__not_understood():
    conv = cnet(("a@x",))
    start = conv.start("x", T0)
    conv.on_timeout(T0 + 5)
    late = conv.on_message(answer(cfp_to(start, "a@x"), P.PROPOSE, "1", "a@x"), T0 + 6)
    assert late.send[0].performative is P.NOT_UNDERSTOOD and conv.silent == ["a@x"]


def test_contract_net__accepted_never_reports__unfinished_at_result_timeout():
    conv = cnet(("a@x",))
    start = conv.start("x", T0)
    conv.on_message(answer(cfp_to(start, "a@x"), P.PROPOSE, "1", "a@x"), T0 + 1)
    conv.decide(["a@x"], T0 + 1)
    assert conv.on_timeout(T0 + 20).events == ()
    assert conv.on_timeout(T0 + 21).ended.outcome.unfinished == ("a@x",)


def test_contract_net__nothing_accepted__ends_at_once():
    conv = cnet(("a@x",))
    start = conv.start("x", T0)
    conv.on_message(answer(cfp_to(start, "a@x"), P.PROPOSE, "1", "a@x"), T0 + 1)
    sent = conv.decide([], T0 + 1)
    assert sent.send[0].performative is P.REJECT_PROPOSAL and sent.ended.outcome.accepted == ()


def test_contract_net__undecodable_propose__not_understood_counted():
    conv = cnet(("a@x",))
    start = conv.start("x", T0)
    actions = conv.on_message(answer(cfp_to(start, "a@x"), P.PROPOSE, "{bad", "a@x"), T0 + 1)
    assert actions.send[0].performative is P.NOT_UNDERSTOOD
    assert kinds(actions) == ["ProposalsDue"] and conv.not_understood == ["a@x"]


def test_iterated_contract_net__second_round_to_one_proposer__then_accepted():
    conv = cnet(("a@x", "b@x"), iterated=True)
    start = conv.start({"price": 10}, T0)
    conv.on_message(answer(cfp_to(start, "a@x"), P.PROPOSE, "9", "a@x"), T0 + 1)
    conv.on_message(answer(cfp_to(start, "b@x"), P.PROPOSE, "8", "b@x"), T0 + 1)
    second = conv.decide(Iterate({"price": 7}, to=("b@x",)), T0 + 2)
    assert sorted((m.receivers[0], m.performative) for m in second.send) == [
        ("a@x", P.REJECT_PROPOSAL), ("b@x", P.CFP)]
    cfp2 = cfp_to(second, "b@x")
    due = conv.on_message(answer(cfp2, P.PROPOSE, "7", "b@x"), T0 + 3)
    assert due.events[0].round == 2
    conv.decide(["b@x"], T0 + 3)
    assert conv.outcome is None and conv.accepted == ("b@x",)


def test_contract_net__decide_when_none_due__error():
    conv = cnet(("a@x",))
    conv.start("x", T0)
    with pytest.raises(AclError, match="no decision is due"):
        conv.decide([], T0)


# -- responders -----------------------------------------------------------------------------

def test_responder__request_agree_inform__session_follows_table():
    sessions = ResponderSessions("fipa-request", address=PEER)
    request = opening()
    admitted = sessions.receive(request, T0)
    assert isinstance(admitted, Admitted) and sessions.state("c-1", ME) == "REQUESTED"
    agree, _ = sessions.reply(request, P.AGREE, "", "t")
    result, _ = sessions.reply(request, P.INFORM, '{"n":2}', "t")
    assert agree.in_reply_to == "w-1" and result.receivers == (ME,)
    assert sessions.state("c-1", ME) == "DONE"
    with pytest.raises(AclError, match="out of sequence"):
        sessions.reply(request, P.INFORM, "", "t")


def test_responder__reused_conversation_id_and_non_opening__not_understood():
    sessions = ResponderSessions("fipa-request", address=PEER)
    sessions.receive(opening(), T0)
    again = sessions.receive(opening(), T0)
    assert "already in use" in again.send[0].content
    stray = sessions.receive(opening(P.AGREE).replace(conversation_id="c-2"), T0)
    assert "opens no fipa-request" in stray.send[0].content
    no_id = sessions.receive(opening().replace(conversation_id=""), T0)
    assert "needs a conversation-id" in no_id.send[0].content


def test_responder__memory_bound__oldest_session_forgotten():
    sessions = ResponderSessions("fipa-request", address=PEER, memory=2)
    for i in range(3):
        sessions.receive(opening().replace(conversation_id=f"c-{i}"), T0)
    assert list(sessions.sessions) == [("c-1", ME), ("c-2", ME)]
    assert sessions.forgotten == [("c-0", ME)]


def test_responder__contract_net_proposal_unanswered_past_its_reply_by__timed_out():
    sessions = ResponderSessions("fipa-contract-net", address=PEER)
    cfp = opening(P.CFP, "fipa-contract-net")
    sessions.receive(cfp, T0)
    sessions.reply(cfp, P.PROPOSE, "1", "t", reply_by=utc_at(T0 + 3))
    assert sessions.expire(T0 + 2).log == ()
    assert len(sessions.expire(T0 + 4).log) == 1 and sessions.state("c-1", ME) == "TIMED_OUT"


def test_responder__iterated_cfp_in_proposed__next_round_not_reuse():
    sessions = ResponderSessions("fipa-iterated-contract-net", address=PEER)
    cfp = opening(P.CFP, "fipa-iterated-contract-net")
    sessions.receive(cfp, T0)
    proposal, _ = sessions.reply(cfp, P.PROPOSE, "1", "t")
    second = AclMessage(performative=P.CFP, sender=ME, receivers=(PEER,), content="2",
                        protocol="fipa-iterated-contract-net", conversation_id="c-1",
                        in_reply_to=proposal.reply_with, reply_with="w-2")
    assert isinstance(sessions.receive(second, T0 + 1), Admitted)


# -- what the objects send, replayed by the trace checker (the one replay engine) ------------

def _checked(sent):
    """`sent`: (t, sender, msg) in order; the trace checker's report on them."""
    from magarro.platform.trace_check import check_trace
    from magarro.platform.trace_messages import trace_from_lines
    from magarro.platform.tracing import encode_record, trace_record

    lines = [encode_record(trace_record("send", who, msg, f"m-{i}", t)).decode()
             for i, (t, who, msg) in enumerate(sent)]
    return check_trace(trace_from_lines(lines))


def test_contract_net_objects_both_sides__trace_checker_finds_no_violation():
    # initiator object <-> two responder objects, all through what each one returns
    conv = cnet(("a@x", "b@x"))
    sides = {r: ResponderSessions("fipa-contract-net", address=r) for r in ("a@x", "b@x")}
    sent, t = [], T0

    def deliver(actions):
        for msg in actions.send:
            sent.append((t, msg.sender, msg))
            (to,) = msg.receivers
            if to == ME:
                deliver(conv.on_message(msg, t))
            elif isinstance(sides[to].receive(msg, t), Admitted):
                if msg.performative is P.CFP:
                    deliver_reply(sides[to], msg, P.PROPOSE if to == "a@x" else P.REFUSE, "1")
                elif msg.performative is P.ACCEPT_PROPOSAL:
                    deliver_reply(sides[to], msg, P.INFORM, '{"done":1}')

    def deliver_reply(side, msg, performative, content):
        reply, _ = side.reply(msg, performative, content, "t")
        sent.append((t, reply.sender, reply))
        actions = conv.on_message(reply, t)
        for event in actions.events:
            if isinstance(event, ProposalsDue):
                actions = actions + conv.decide([p.sender for p in event.proposals], t)
        deliver(actions)

    deliver(conv.start("x", t))
    assert conv.outcome is not None and conv.outcome.accepted == ("a@x",)
    assert conv.outcome.refused == ("b@x",) and "a@x" in conv.outcome.results
    report = _checked(sent)
    assert report.ok, [v.describe() for v in report.violations]
    assert report.checked_messages == len(sent) == 6  # 2 cfp, propose, refuse, accept, inform


def test_request_object_late_inform__refused_live_and_flagged_late_on_replay():
    conv = DialogueInitiator(opening(timeout=5.0), decode=decode)
    request = conv.start().send[0]
    late = answer(request, P.INFORM)
    refused = conv.on_message(late, T0 + 6)  # the live session refuses it ...
    assert "late" in refused.send[0].content
    report = _checked([(T0, ME, request), (T0 + 6, PEER, late)])
    assert [str(v.kind) for v in report.violations] == ["late-reply"]  # ... the replay flags it
