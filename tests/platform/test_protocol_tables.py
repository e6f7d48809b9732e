"""Protocol state tables: completeness, sessions, and random performatives (trace replay:
tests/trace/test_trace_check.py and tests/platform/test_conversations.py)."""

from collections import deque

import pytest
from hypothesis import given, settings, strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, rule

from magarro.platform.acl import Performative as P
from magarro.platform.protocols import PROTOCOLS, UnknownProtocol, table_for
from magarro.platform.protocols.table import TIMEOUT, Session, Side

I, R = Side.INITIATOR, Side.RESPONDER
TABLES = sorted(PROTOCOLS.values(), key=lambda t: t.name)


@pytest.mark.parametrize("table", TABLES, ids=lambda t: t.name)
def test_table__every_state_reachable_from_start(table):
    seen, todo = {table.initial}, deque([table.initial])
    while todo:
        state = todo.popleft()
        for (s, _, _), after in table.transitions.items():
            if s == state and after not in seen:
                seen.add(after)
                todo.append(after)
    assert seen == table.states


@pytest.mark.parametrize("table", TABLES, ids=lambda t: t.name)
def test_table__terminals_have_no_exits_and_non_terminals_do(table):
    for state in table.states:
        exits = [k for k in table.transitions if k[0] == state]
        assert bool(exits) != (state in table.terminals), state


@pytest.mark.parametrize("table", TABLES, ids=lambda t: t.name)
def test_table__not_understood_ends_every_live_state(table):
    for state in table.states - table.terminals - {table.initial}:
        for side in Side:
            assert table.next_state(state, side, P.NOT_UNDERSTOOD) == "NOT_UNDERSTOOD"


def test_table_for__unknown__names_known():
    with pytest.raises(UnknownProtocol, match="fipa-request"):
        table_for("fipa-shout")


def test_request__agree_then_inform__done():
    # request -> agree -> inform
    s = Session(table_for("fipa-request"))
    assert s.feed(I, P.REQUEST, reply_with="q1").after == "REQUESTED"
    assert s.feed(R, P.AGREE, in_reply_to="q1").after == "AGREED"
    assert s.feed(R, P.INFORM, in_reply_to="q1").after == "DONE"
    assert s.done


def test_request__inform_answering_another_message__out_of_sequence():
    s = Session(table_for("fipa-request"))
    s.feed(I, P.REQUEST, reply_with="q1")
    move = s.feed(R, P.INFORM, in_reply_to="q0")
    assert not move.ok and "does not answer" in move.reason and s.state == "REQUESTED"


def test_request__reply_after_reply_by__late():
    s = Session(table_for("fipa-request"))
    s.feed(I, P.REQUEST, reply_with="q1", reply_by=100.0, now=99.0)
    move = s.feed(R, P.INFORM, in_reply_to="q1", now=100.5)
    assert not move.ok and move.reason.startswith("late")
    assert s.timeout().after == "TIMED_OUT"
    assert not s.feed(R, P.INFORM, in_reply_to="q1").ok


def test_contract_net__propose_then_fail():
    # cfp -> propose -> accept -> failure
    s = Session(table_for("fipa-contract-net"))
    for side, p in [(I, P.CFP), (R, P.PROPOSE), (I, P.ACCEPT_PROPOSAL), (R, P.FAILURE)]:
        assert s.feed(side, p).ok
    assert s.state == "FAILED" and s.done


def test_iterated_contract_net__second_round_allowed_plain_is_not():
    moves = [(I, P.CFP), (R, P.PROPOSE), (I, P.CFP), (R, P.PROPOSE), (I, P.ACCEPT_PROPOSAL)]
    iterated = Session(table_for("fipa-iterated-contract-net"))
    assert all(iterated.feed(side, p).ok for side, p in moves)
    plain = Session(table_for("fipa-contract-net"))
    assert [plain.feed(side, p).ok for side, p in moves] == [True, True, False, False, True]


def test_subscribe__notifications_then_cancel():
    s = Session(table_for("fipa-subscribe"))
    for side, p in [(I, P.SUBSCRIBE), (R, P.AGREE), (R, P.INFORM), (R, P.INFORM), (I, P.CANCEL),
                    (R, P.INFORM)]:
        assert s.feed(side, p).ok, (side, p)
    assert s.state == "CANCELLED"


def test_move__log_line_follows_conversation():
    s = Session(table_for("fipa-contract-net"))
    s.feed(I, P.CFP)
    line = s.feed(R, P.PROPOSE).log_line("7f3a9c00", I, "render-3@localhost")
    assert line == "conv=7f3a9c00 role=initiator CFP_SENT -> PROPOSED propose peer=render-3"


PERFORMATIVES = [str(p) for p in P] + [TIMEOUT]


@settings(max_examples=60, deadline=None)
@given(table=st.sampled_from(TABLES),
       moves=st.lists(st.tuples(st.sampled_from(list(Side)), st.sampled_from(PERFORMATIVES)),
                      max_size=30))
def test_random_performatives__legal_move_or_unchanged(table, moves):
    s = Session(table)
    for side, performative in moves:
        before = (s.state, dict(s.awaiting), dict(s.deadline))
        move = s.timeout(side) if performative == TIMEOUT else s.feed(side, performative)
        expected = table.next_state(before[0], side, performative)
        if move.ok:
            assert expected == s.state and before[0] not in table.terminals
        else:
            assert (s.state, s.awaiting, s.deadline) == before
            assert expected is None or before[0] in table.terminals


class RequestMachine(RuleBasedStateMachine):
    """Random messages with random in-reply-to links: the session never leaves the table."""

    def __init__(self):
        super().__init__()
        self.session = Session(table_for("fipa-request"))

    @rule(side=st.sampled_from(list(Side)), performative=st.sampled_from(PERFORMATIVES[:-1]),
          link=st.sampled_from(["", "w1", "w2"]), reply_with=st.sampled_from(["", "w1", "w2"]))
    def message(self, side, performative, link, reply_with):
        before = self.session.state
        move = self.session.feed(side, performative, in_reply_to=link, reply_with=reply_with)
        assert move.ok or self.session.state == before

    @rule()
    def timer(self):
        self.session.timeout()

    @invariant()
    def state_known(self):
        assert self.session.state in self.session.table.states


TestRequestMachine = RequestMachine.TestCase
TestRequestMachine.settings = settings(max_examples=40, stateful_step_count=20, deadline=None)
