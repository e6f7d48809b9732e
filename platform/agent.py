"""`FipaAgent`: the base of every agent of the platform, a SPADE agent that speaks FIPA ACL.

What it adds to `spade.agent.Agent`:

- `await send_acl(msg)`: one SPADE message per receiver through `magarro.platform.codec`
  (in-process receivers get the object, others XMPP), each send traced.
- Every dispatched message (XMPP or in-process: `dispatch` is the one entry of both) is decoded
  and traced, then routed to exactly one place: the conversation behaviour waiting on its
  conversation-id, else the responder registered for its protocol, else user behaviours whose
  template matches (SPADE's rule), else the catch-all, which answers not-understood with the
  reason. Nothing is dropped silently; a not-understood is never answered (no loops).
  Behaviours without a template (sweepers, heartbeats) never get messages: before, a `cfp` to
  the DF fell into its lease sweeper's mailbox, unanswered and growing for ever.
- Flow control (`magarro.platform.flow_control`): messages that come over XMPP pass a
  per-sender token bucket first; a flooding sender waits in its own bounded backlog, so that
  others are served at once, and beyond the backlog its messages are dropped with one
  not-understood now and then. Agents of this process (in-process delivery) have no limit.
- Initiator helpers, each a thin SPADE behaviour driving a `magarro.platform.protocols` table
  (template on conversation-id, receive timeout from reply-by):
  `await request(to, content, ontology=, timeout=, agree_timeout=None) -> Outcome`,
  `await query(to, content, ontology=, ref=True, timeout=) -> Outcome`,
  `await contract_net(cfp_to, content, ontology=, evaluate=, deadline=, result_timeout=,
  iterated=False) -> ContractNetOutcome` (`evaluate(list[Proposal]) -> accepted JIDs | Iterate`),
  `await subscribe(to, content, ontology=, on_inform=, timeout=) -> SubscriptionHandle`
  (`.outcome`, `.active`, `await .cancel()`).
- Responder registration: `serve_requests(ontology, handler)`, `serve_queries(ontology,
  handler)`, `serve_contract_net(ontology, on_cfp, on_accept, on_reject=None)`,
  `serve_subscriptions(ontology, on_subscribe, on_cancel=None)` (handlers get an `Incoming` and
  return a `Reply`, see `magarro.platform.interaction`; a subscription handler gets the
  `Subscription` as `incoming.subscription`... see `Subscription`). Content that does not decode,
  an unknown ontology, an out-of-sequence performative and a reused conversation-id get
  not-understood with the reason; a handler that raises gets failure.
- Unique conversation-ids and per-receiver reply-with; responders echo in-reply-to.
- One log line per state change: `conv=7f3a role=initiator CFP_SENT -> PROPOSED propose
  peer=render-3` (logger `magarro.agent.<name>`).
- SPADE's `agent.traces` is bounded to `TRACE_KEEP` messages (SPADE keeps 1000 with bodies).

The trace recorder is `TraceRecorder.from_env()` (`$MAGARRO_TRACE`) unless `recorder=` is given.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections import OrderedDict
from collections.abc import Awaitable, Callable, Mapping, Sequence
from datetime import datetime, timedelta, timezone
from typing import Any

from spade.agent import Agent
from spade.behaviour import CyclicBehaviour, OneShotBehaviour
from spade.message import Message
from spade.template import Template
from spade.trace import TraceStore

from magarro.ontology.errors import ERROR_ONTOLOGY, error_content
from magarro.ontology.language import ContentError, ontology_named
from magarro.platform import codec
from magarro.platform.acl import AclError, AclMessage, Performative, new_id
from magarro.platform.flow_control import FlowControl
from magarro.platform.interaction import (
    ContractNetOutcome, Incoming, Iterate, Outcome, Proposal, Reply,
)
from magarro.platform.protocols import contract_net, query, request, subscribe, table_for
from magarro.platform.protocols.table import Session, Side
from magarro.platform.tracing import TraceRecorder

__all__ = ["FipaAgent", "Subscription", "SubscriptionHandle"]

P = Performative
TRACE_KEEP = 100
DEFAULT_TIMEOUT = 10.0
RESPONDER_MEMORY = 4096  # finished responder sessions kept to spot reused conversation-ids
_ONTOLOGY_FREE = {P.NOT_UNDERSTOOD}


def _utc_in(seconds: float) -> datetime:
    return datetime.now(timezone.utc) + timedelta(seconds=seconds)


def _remaining(deadline: float) -> float:
    return max(deadline - time.monotonic(), 0.0)


class _CatchAll(CyclicBehaviour):
    """Gets every message nothing else takes, and answers not-understood."""

    async def run(self) -> None:
        spade_msg = await self.receive(timeout=1.0)
        if spade_msg is not None:
            await self.agent._not_understood_raw(spade_msg, self.agent._unrouted_reason(spade_msg))


class _Conversation(OneShotBehaviour):
    """Drives one initiated conversation (one or several sessions) to its end."""

    def __init__(self, runner: Callable[[_Conversation], Awaitable[Any]]) -> None:
        super().__init__()
        self._runner = runner
        self.result: asyncio.Future = asyncio.get_event_loop().create_future()

    async def run(self) -> None:
        try:
            value = await self._runner(self)
        except BaseException as error:  # noqa: BLE001 (handed to the awaiting caller)
            if not self.result.done():
                self.result.set_exception(error)
            if isinstance(error, asyncio.CancelledError):
                raise
            return
        if not self.result.done():
            self.result.set_result(value)

    async def next_envelope(self, deadline: float) -> codec.Envelope | None:
        """The next well-formed message of this conversation before `deadline` (monotonic)."""
        while True:
            left = _remaining(deadline)
            if left <= 0:
                return None
            spade_msg = await self.receive(timeout=left)
            if spade_msg is None:
                return None
            try:
                return codec.from_spade(spade_msg)
            except codec.CodecError:  # dispatch answered it already
                continue


class _Responder(CyclicBehaviour):
    """Serves one protocol: opens a session per (conversation-id, initiator) and runs the
    handler of each message in its own task."""

    def __init__(self, protocol: str, ontology: str,
                 handlers: dict[Performative, Callable[..., Awaitable[Any]]]) -> None:
        super().__init__()
        self.protocol = protocol
        self.table = table_for(protocol)
        self.ontology = ontology
        self.handlers = handlers
        self.sessions: OrderedDict[tuple[str, str], Session] = OrderedDict()
        self.extra: dict[tuple[str, str], Any] = {}

    async def run(self) -> None:
        spade_msg = await self.receive(timeout=1.0)
        if spade_msg is None:
            return
        try:
            envelope = codec.from_spade(spade_msg)
        except codec.CodecError:
            return
        await self.agent._respond(self, envelope)


class Subscription:
    """The responder's side of one subscription: `await notify(content)` sends an inform."""

    def __init__(self, agent: FipaAgent, responder: _Responder, opening: AclMessage) -> None:
        self.agent = agent
        self._responder = responder
        self.opening = opening
        self.subscriber = opening.sender
        self.key = (opening.conversation_id, opening.sender)

    @property
    def active(self) -> bool:
        session = self._responder.sessions.get(self.key)
        return session is not None and session.state == "SUBSCRIBED"

    async def notify(self, content: Any, *, ontology: str | None = None) -> bool:
        """Sends one notification; False (nothing sent) when the subscription is not active."""
        if not self.active:
            return False
        await self.agent._reply_in(self._responder, self.opening, P.INFORM, content, ontology)
        return True


class SubscriptionHandle:
    """The initiator's side of one subscription."""

    def __init__(self) -> None:
        self.outcome: Outcome | None = None  # the agree/refuse answer, then how it ended
        self.active = False
        self._cancel: asyncio.Future | None = None
        self.ended: asyncio.Future = asyncio.get_event_loop().create_future()

    async def cancel(self, timeout: float = DEFAULT_TIMEOUT) -> Outcome:
        if self.active and self._cancel is not None and not self._cancel.done():
            self._cancel.set_result(timeout)
        return await asyncio.shield(self.ended)


class FipaAgent(Agent):
    """A SPADE agent speaking FIPA ACL: codec, tracing, catch-all, protocol helpers."""

    def __init__(self, jid: str, password: str, *, port: int = 5222,
                 verify_security: bool = False, recorder: TraceRecorder | None = None) -> None:
        super().__init__(jid, password, port=port, verify_security=verify_security)
        self.traces = TraceStore(size=TRACE_KEEP)
        self.recorder = recorder if recorder is not None else TraceRecorder.from_env()
        self.log = logging.getLogger(f"magarro.agent.{self.jid.user}")
        self.catch_all = _CatchAll()
        self.add_behaviour(self.catch_all)
        self.flow = FlowControl.from_env()
        self._releasing: asyncio.Future | None = None

    # -- identity -------------------------------------------------------------------------

    @property
    def address(self) -> str:
        """This agent's bare JID, the `sender` of what it sends."""
        return str(self.jid.bare)

    # -- sending and receiving ------------------------------------------------------------

    async def send_acl(self, msg: AclMessage) -> str:
        """Sends `msg` to each receiver; returns its trace msg_id. AclError (CodecError) when it
        cannot be sent as it is."""
        if not msg.sender:
            msg = msg.replace(sender=self.address)
        msg_id = new_id("m-")
        copies = codec.to_spade(msg, msg_id)
        if self.recorder is not None:
            self.recorder.record("send", self.address, msg, msg_id)
        for copy in copies:
            to = str(copy.to)
            if self.container.has_agent(to):
                self.container.get_agent(to).dispatch(copy)
            elif self.client is not None:
                copy.prepare(self.client).send()
            else:
                raise AclError(f"{self.address} is not connected; cannot send to {to}")
            self.traces.append(copy, category="send")
        return msg_id

    def _message_received(self, stanza) -> list:
        """SPADE's entry of a message that came over XMPP: flow control, then `dispatch`. The
        sender is read from the raw stanza, so a message that waits or is dropped costs no
        conversion (a flood is dropped at the cost of reading its `from`)."""
        sender = str(stanza["from"].bare)
        if self.flow is None or not sender:
            return self.dispatch(Message.from_node(stanza))
        now = time.monotonic()
        verdict = self.flow.admit(sender, now, stanza)
        if verdict == "pass":
            return self.dispatch(Message.from_node(stanza))
        if verdict == "wait":
            if self._releasing is None or self._releasing.done():
                self._releasing = asyncio.ensure_future(self._release_waiting())
        elif self.flow.should_notice(sender, now):
            self.log.warning("flow control: dropping messages from %s", sender)
            return [self.submit(self._not_understood_raw(
                Message.from_node(stanza),
                f"{self.address} is dropping messages from {sender}: more than "
                f"{self.flow.backlog} waiting (at most {self.flow.rate:g} per second are "
                f"handled, after a burst of {self.flow.burst})"))]
        return []

    async def _release_waiting(self) -> None:
        """Hands the messages that waited for their sender's turn on, at its rate."""
        while True:
            wait = self.flow.next_release(time.monotonic())
            if wait is None:
                return
            await asyncio.sleep(wait)
            if not self.is_alive():
                return
            for _, stanza in self.flow.release(time.monotonic()):
                self.dispatch(Message.from_node(stanza))

    def dispatch(self, msg) -> list:
        """The one entry of every incoming message (XMPP and in-process)."""
        try:
            envelope = codec.from_spade(msg)
        except codec.CodecError as error:
            self.traces.append(msg, category="malformed")
            self.log.warning("malformed message from %s: %s", msg.sender, error)
            return [self.submit(self._not_understood_raw(msg, str(error)))]
        if self.recorder is not None:
            self.recorder.record("recv", self.address, envelope.acl, envelope.msg_id)
        self.traces.append(msg, category="recv")
        matched = [b for b in self.behaviours if b is not self.catch_all
                   and b.template is not None and b.match(msg)]
        conversations = [b for b in matched if isinstance(b, _Conversation)]
        responders = [b for b in matched if isinstance(b, _Responder)]
        targets = conversations[:1] or responders[:1] or matched or [self.catch_all]
        return [self.submit(b.enqueue(msg)) for b in targets]

    def _unrouted_reason(self, spade_msg) -> str:
        try:
            acl = codec.from_spade(spade_msg).acl
        except codec.CodecError as error:
            return str(error)
        openings = self._openings(acl.protocol)
        if acl.conversation_id and openings and acl.performative not in openings:
            return (f"no open conversation {acl.conversation_id!r} here for {acl.performative}"
                    " (it ended, timed out, or never existed): out of sequence")
        return (f"{self.address} serves no {acl.protocol or 'protocol-less'} "
                f"{acl.performative} (ontology {acl.ontology or 'none'})")

    @staticmethod
    def _openings(protocol: str) -> frozenset[str]:
        try:
            return table_for(protocol).opening
        except KeyError:
            return frozenset()

    async def _not_understood_raw(self, spade_msg, reason: str) -> None:
        """Answers a message (maybe not even ACL) with not-understood, unless it is one."""
        performative = spade_msg.get_metadata(codec.PERFORMATIVE) or ""
        sender = str(spade_msg.sender.bare) if spade_msg.sender else ""
        if performative.lower() == P.NOT_UNDERSTOOD or not sender or sender == self.address:
            self.log.info("dropped not-understood from %s: %s", sender, reason)
            return
        self.log.warning("not-understood to %s: %s", sender, reason)
        reply = AclMessage(
            performative=P.NOT_UNDERSTOOD, sender=self.address, receivers=(sender,),
            content=error_content(reason[:2000]), ontology=ERROR_ONTOLOGY,
            protocol=spade_msg.get_metadata(codec.PROTOCOL) or "",
            conversation_id=spade_msg.get_metadata(codec.CONVERSATION_ID) or
            spade_msg.thread or "",
            in_reply_to=spade_msg.get_metadata(codec.REPLY_WITH) or "")
        try:
            await self.send_acl(reply)
        except AclError as error:  # the sender's own identifiers cannot travel back
            self.log.warning("cannot answer %s: %s", sender, error)

    def _decode(self, msg: AclMessage, ontology: str | None = None) -> Any:
        """The decoded content of `msg` (None for empty content); ContentError otherwise."""
        if not msg.content:
            return None
        name = msg.ontology or ontology or ""
        if not name:
            raise ContentError("content without an ontology")
        return ontology_named(name).decode(msg.content)

    def _encode(self, content: Any, ontology: str) -> str:
        if content is None:
            return ""
        if isinstance(content, str):
            return content
        return ontology_named(ontology).encode(content)

    # -- initiator helpers -----------------------------------------------------------------

    async def _initiate(self, runner: Callable[[_Conversation], Awaitable[Any]],
                        conversation_id: str) -> Any:
        behaviour = _Conversation(runner)
        self.add_behaviour(behaviour, Template(metadata={codec.CONVERSATION_ID: conversation_id}))
        return await behaviour.result

    async def request(self, to: str, content: Any, *, ontology: str,
                      timeout: float = DEFAULT_TIMEOUT,
                      performative: Performative = P.REQUEST,
                      user_params: tuple[tuple[str, str], ...] = (),
                      agree_timeout: float | None = None) -> Outcome:
        """Runs fipa-request (or fipa-query for query-if/query-ref) with `to`; `user_params`
        ("X-" parameters, e.g. a credential, which the trace does not record) go with it. With
        `agree_timeout`, a responder that sent no answer at all (agree, or the result) within
        that many seconds ends the conversation as timed out: a long `timeout` for the result
        is then never spent waiting on an agent that is not there."""
        protocol = query.NAME if performative in (P.QUERY_IF, P.QUERY_REF) else request.NAME
        conversation_id = new_id("c-")
        opening = AclMessage(performative=performative, sender=self.address, receivers=(to,),
                             content=self._encode(content, ontology), ontology=ontology,
                             protocol=protocol, conversation_id=conversation_id,
                             reply_with=new_id("w-"), reply_by=_utc_in(timeout),
                             user_params=user_params)

        async def run(conv: _Conversation) -> Outcome:
            session = Session(table_for(protocol), Side.INITIATOR)
            deadline = time.monotonic() + timeout
            self._log(session.sent(opening), opening, to)
            await self.send_acl(opening)
            return await self._await_end(
                conv, session, opening, to, deadline, ontology,
                answer_by=None if agree_timeout is None else time.monotonic() + agree_timeout)

        return await self._initiate(run, conversation_id)

    async def query(self, to: str, content: Any, *, ontology: str, ref: bool = True,
                    timeout: float = DEFAULT_TIMEOUT) -> Outcome:
        """Runs fipa-query: query-ref (`ref=True`) or query-if."""
        return await self.request(to, content, ontology=ontology, timeout=timeout,
                                  performative=P.QUERY_REF if ref else P.QUERY_IF)

    async def _await_end(self, conv: _Conversation, session: Session, opening: AclMessage,
                         peer: str, deadline: float, ontology: str,
                         on_inform: Callable[[Incoming], Any] | None = None,
                         handle: SubscriptionHandle | None = None,
                         answer_by: float | None = None) -> Outcome:
        agreed = False
        while not session.done:
            first = answer_by is not None and not agreed and answer_by < deadline
            envelope = await conv.next_envelope(answer_by if first else deadline)
            if envelope is None:
                self._log(session.timeout(), opening, peer)
                reason = "no agree nor any answer in time: not taking part" if first \
                    else "no answer before the deadline"
                return Outcome("timed-out", None, None, agreed, reason)
            msg = envelope.acl
            move = session.received(msg, time.time())
            self._log(move, msg, msg.sender)
            if not move.ok:
                await self._reply_not_understood(msg, move.reason)
                continue
            try:
                content = self._decode(msg, ontology)
            except ContentError as error:
                reply = msg.reply(P.NOT_UNDERSTOOD, sender=self.address,
                                  content=error_content(str(error)), ontology=ERROR_ONTOLOGY)
                session.sent(reply)
                await self.send_acl(reply)
                return Outcome("not-understood", msg, None, agreed, str(error))
            if msg.performative is P.AGREE:
                agreed = True
                if handle is not None:
                    handle.active = True
                    handle.outcome = Outcome("agreed", msg, content, True)
                    deadline = time.monotonic() + 1e9  # notifications have no deadline
                continue
            if session.state == "SUBSCRIBED" and handle is not None:
                handle.active = True
                deadline = time.monotonic() + 1e9  # notifications have no deadline
                if on_inform is not None:
                    result = on_inform(Incoming(msg, content, envelope.msg_id))
                    if asyncio.iscoroutine(result):
                        await result
                continue
            if session.done:
                reason = content.reason if msg.ontology == ERROR_ONTOLOGY and content else ""
                return Outcome(session.state.lower().replace("_", "-"), msg, content, agreed,
                               reason)
        return Outcome(session.state.lower().replace("_", "-"), None, None, agreed)

    async def subscribe(self, to: str, content: Any, *, ontology: str,
                        on_inform: Callable[[Incoming], Any] | None = None,
                        timeout: float = DEFAULT_TIMEOUT) -> SubscriptionHandle:
        """Runs fipa-subscribe with `to`; returns once it is agreed (or ended). Each
        notification goes to `on_inform`; `await handle.cancel()` ends it."""
        conversation_id = new_id("c-")
        handle = SubscriptionHandle()
        first_answer: asyncio.Future = asyncio.get_event_loop().create_future()
        opening = AclMessage(performative=P.SUBSCRIBE, sender=self.address, receivers=(to,),
                             content=self._encode(content, ontology), ontology=ontology,
                             protocol=subscribe.NAME, conversation_id=conversation_id,
                             reply_with=new_id("w-"), reply_by=_utc_in(timeout))

        async def run(conv: _Conversation) -> Outcome:
            session = Session(table_for(subscribe.NAME), Side.INITIATOR)
            self._log(session.sent(opening), opening, to)
            await self.send_acl(opening)
            handle._cancel = asyncio.get_event_loop().create_future()
            waiter = asyncio.ensure_future(self._await_end(
                conv, session, opening, to, time.monotonic() + timeout, ontology, on_inform,
                handle))
            while not waiter.done():
                if handle.active and not first_answer.done():
                    first_answer.set_result(None)
                done, _ = await asyncio.wait({waiter, handle._cancel}, timeout=0.05,
                                             return_when=asyncio.FIRST_COMPLETED)
                if handle._cancel in done and not waiter.done():
                    waiter.cancel()
                    cancel = opening.replace(performative=P.CANCEL, content="",
                                             reply_with=new_id("w-"),
                                             reply_by=_utc_in(handle._cancel.result()))
                    self._log(session.sent(cancel), cancel, to)
                    await self.send_acl(cancel)
                    waiter = asyncio.ensure_future(self._await_end(
                        conv, session, cancel, to,
                        time.monotonic() + handle._cancel.result(), ontology))
                    handle._cancel = asyncio.get_event_loop().create_future()
            outcome = waiter.result()
            handle.active = False
            handle.outcome = outcome
            handle.ended.set_result(outcome)
            if not first_answer.done():
                first_answer.set_result(None)
            return outcome

        task = self._initiate(run, conversation_id)
        finished = asyncio.ensure_future(task)
        await asyncio.wait({finished, first_answer}, return_when=asyncio.FIRST_COMPLETED)
        return handle

    async def contract_net(self, cfp_to: Sequence[str], content: Any, *, ontology: str,
                           evaluate: Callable[[list[Proposal]], Any],
                           deadline: float = DEFAULT_TIMEOUT,
                           result_timeout: float = DEFAULT_TIMEOUT,
                           iterated: bool = False, max_rounds: int = 5,
                           on_result: Callable[[Incoming], Any] | None = None
                           ) -> ContractNetOutcome:
        """Runs (iterated) contract net. `evaluate(proposals)` returns the JIDs to accept (the
        others are rejected), or a mapping JID -> content to accept each with that content
        (e.g. the task awarded; by default the accept echoes the proposal), or, when
        `iterated`, an `Iterate` for another round. `on_result(incoming)` is called for each
        inform or failure after an accept as it arrives, so the initiator need not wait for the
        slowest responder. Both may be coroutine functions."""
        protocol = contract_net.ITERATED_NAME if iterated else contract_net.NAME
        conversation_id = new_id("c-")
        responders = tuple(dict.fromkeys(cfp_to))
        if not responders:
            raise AclError("contract net needs at least one responder")

        async def run(conv: _Conversation) -> ContractNetOutcome:
            table = table_for(protocol)
            sessions = {r: Session(table, Side.INITIATOR) for r in responders}
            last: dict[str, AclMessage] = {}
            proposals: dict[str, Proposal] = {}
            refused, not_understood, silent = [], [], []
            round_content, round_to, rounds = content, responders, 0
            while True:
                rounds += 1
                reply_by = _utc_in(deadline)
                for r in round_to:
                    cfp = AclMessage(performative=P.CFP, sender=self.address, receivers=(r,),
                                     content=self._encode(round_content, ontology),
                                     ontology=ontology, protocol=protocol,
                                     conversation_id=conversation_id, reply_with=new_id("w-"),
                                     reply_by=reply_by)
                    self._log(sessions[r].sent(cfp), cfp, r)
                    last[r] = cfp
                    await self.send_acl(cfp)
                waiting = set(round_to)
                round_proposals: dict[str, Proposal] = {}
                until = time.monotonic() + deadline
                while waiting:
                    envelope = await conv.next_envelope(until)
                    if envelope is None:
                        break
                    msg = envelope.acl
                    session = sessions.get(msg.sender)
                    if session is None:
                        await self._reply_not_understood(msg, "not a responder of this cfp")
                        continue
                    move = session.received(msg, time.time())
                    self._log(move, msg, msg.sender)
                    if not move.ok:
                        await self._reply_not_understood(msg, move.reason)
                        continue
                    waiting.discard(msg.sender)
                    if msg.performative is P.PROPOSE:
                        try:
                            value = self._decode(msg, ontology)
                        except ContentError as error:
                            nu = msg.reply(P.NOT_UNDERSTOOD, sender=self.address,
                                           content=error_content(str(error)),
                                           ontology=ERROR_ONTOLOGY)
                            session.sent(nu)
                            await self.send_acl(nu)
                            not_understood.append(msg.sender)
                            continue
                        round_proposals[msg.sender] = Proposal(msg.sender, msg, value)
                        last[msg.sender] = msg
                    elif msg.performative is P.REFUSE:
                        refused.append(msg.sender)
                    else:
                        not_understood.append(msg.sender)
                for r in waiting:
                    self._log(sessions[r].timeout(), last[r], r)
                    silent.append(r)
                proposals.update(round_proposals)
                decision = evaluate(list(round_proposals.values()))
                if asyncio.iscoroutine(decision):
                    decision = await decision
                if isinstance(decision, Iterate) and iterated and rounds < max_rounds:
                    next_to = tuple(r for r in (decision.to or tuple(round_proposals))
                                    if r in round_proposals)
                    for r in round_proposals:
                        if r not in next_to:
                            await self._answer_proposal(sessions[r], last[r], False)
                    if next_to:
                        round_content, round_to = decision.content, next_to
                        continue
                    accepted: tuple[str, ...] = ()
                else:
                    chosen = () if isinstance(decision, Iterate) else tuple(decision or ())
                    accepted = tuple(r for r in chosen if r in round_proposals)
                    awarded = decision if isinstance(decision, Mapping) else {}
                    for r in round_proposals:
                        await self._answer_proposal(sessions[r], last[r], r in accepted,
                                                    awarded.get(r))
                break
            results, failures = {}, {}
            pending = set(accepted)
            until = time.monotonic() + result_timeout
            while pending:
                envelope = await conv.next_envelope(until)
                if envelope is None:
                    break
                msg = envelope.acl
                session = sessions.get(msg.sender)
                move = session.received(msg, time.time()) if session else None
                if move is None or not move.ok:
                    await self._reply_not_understood(
                        msg, move.reason if move else "not a responder of this cfp")
                    continue
                self._log(move, msg, msg.sender)
                pending.discard(msg.sender)
                try:
                    value = self._decode(msg, ontology)
                except ContentError:
                    value = None
                target = results if msg.performative is P.INFORM else failures
                if msg.performative is P.NOT_UNDERSTOOD:
                    not_understood.append(msg.sender)
                    continue
                target[msg.sender] = Incoming(msg, value, envelope.msg_id)
                if on_result is not None:
                    called = on_result(target[msg.sender])
                    if asyncio.iscoroutine(called):
                        await called
            for r in pending:
                self._log(sessions[r].timeout(), last[r], r)
            return ContractNetOutcome(
                conversation_id=conversation_id, proposals=proposals, accepted=accepted,
                results=results, failures=failures, refused=tuple(refused),
                not_understood=tuple(not_understood), silent=tuple(silent),
                unfinished=tuple(sorted(pending)), rounds=rounds)

        return await self._initiate(run, conversation_id)

    async def _answer_proposal(self, session: Session, proposal: AclMessage, accept: bool,
                               content: Any = None) -> None:
        text = proposal.content if content is None else (
            content if isinstance(content, str) else self._encode(content, proposal.ontology))
        answer = proposal.reply(P.ACCEPT_PROPOSAL if accept else P.REJECT_PROPOSAL,
                                sender=self.address, content=text, reply_with=new_id("w-"))
        self._log(session.sent(answer), answer, proposal.sender)
        await self.send_acl(answer)

    async def _reply_not_understood(self, msg: AclMessage, reason: str) -> None:
        if msg.performative is P.NOT_UNDERSTOOD:
            self.log.info("conv=%s ignored not-understood from %s: %s", msg.conversation_id[:8],
                          msg.sender, reason)
            return
        await self.send_acl(msg.reply(P.NOT_UNDERSTOOD, sender=self.address,
                                      content=error_content(reason), ontology=ERROR_ONTOLOGY))

    def _log(self, move, msg: AclMessage, peer: str, role: Side = Side.INITIATOR) -> None:
        line = move.log_line(msg.conversation_id, role, peer)
        (self.log.info if move.ok else self.log.warning)(line)

    # -- responder registration ------------------------------------------------------------

    def serve(self, protocol: str, ontology: str,
              handlers: dict[Performative, Callable[..., Awaitable[Any]]]) -> _Responder:
        """Serves `protocol`: `handlers` maps each initiator performative to its handler."""
        responder = _Responder(protocol, ontology, handlers)
        self.add_behaviour(responder, Template(metadata={codec.PROTOCOL: protocol}))
        return responder

    def serve_requests(self, ontology: str,
                       handler: Callable[[Incoming], Awaitable[Reply]]) -> _Responder:
        return self.serve(request.NAME, ontology, {P.REQUEST: handler})

    def serve_queries(self, ontology: str,
                      handler: Callable[[Incoming], Awaitable[Reply]]) -> _Responder:
        return self.serve(query.NAME, ontology, {P.QUERY_IF: handler, P.QUERY_REF: handler})

    def serve_contract_net(self, ontology: str, on_cfp: Callable[[Incoming], Awaitable[Reply]],
                           on_accept: Callable[[Incoming], Awaitable[Reply]],
                           on_reject: Callable[[Incoming], Awaitable[None]] | None = None,
                           *, iterated: bool = False) -> _Responder:
        handlers = {P.CFP: on_cfp, P.ACCEPT_PROPOSAL: on_accept}
        if on_reject is not None:
            handlers[P.REJECT_PROPOSAL] = on_reject
        name = contract_net.ITERATED_NAME if iterated else contract_net.NAME
        return self.serve(name, ontology, handlers)

    def serve_subscriptions(self, ontology: str,
                            on_subscribe: Callable[[Incoming, Subscription], Awaitable[Reply]],
                            on_cancel: Callable[[Subscription], Awaitable[None]] | None = None
                            ) -> _Responder:
        """`on_subscribe(incoming, subscription)` answers agree (keep `subscription` and
        `await subscription.notify(term)` later) or refuse."""
        handlers: dict = {P.SUBSCRIBE: on_subscribe}
        if on_cancel is not None:
            handlers[P.CANCEL] = on_cancel
        return self.serve(subscribe.NAME, ontology, handlers)

    async def _respond(self, responder: _Responder, envelope: codec.Envelope) -> None:
        msg = envelope.acl
        key = (msg.conversation_id, msg.sender)
        session = responder.sessions.get(key)
        if msg.performative in responder.table.opening and session is not None \
                and session.state != "PROPOSED":
            await self._reply_not_understood(
                msg, f"conversation-id {msg.conversation_id!r} is already in use")
            return
        if session is None:
            if msg.performative not in responder.table.opening or not msg.conversation_id:
                await self._reply_not_understood(
                    msg, f"{msg.performative} opens no {responder.protocol} conversation"
                    if msg.conversation_id else "a conversation needs a conversation-id")
                return
            session = Session(responder.table, Side.RESPONDER)
            responder.sessions[key] = session
            while len(responder.sessions) > RESPONDER_MEMORY:
                old_key, _ = responder.sessions.popitem(last=False)
                responder.extra.pop(old_key, None)
        move = session.received(msg, time.time())
        self._log(move, msg, msg.sender, Side.RESPONDER)
        if not move.ok:
            await self._reply_not_understood(msg, move.reason)
            return
        if msg.performative is P.NOT_UNDERSTOOD:
            return
        try:
            content = self._decode(msg, responder.ontology)
        except ContentError as error:
            await self._reply_in(responder, msg, P.NOT_UNDERSTOOD, error_content(str(error)),
                                 ERROR_ONTOLOGY)
            return
        handler = responder.handlers.get(msg.performative)
        self.submit(self._run_handler(responder, handler, Incoming(msg, content,
                                                                   envelope.msg_id)))

    async def _run_handler(self, responder: _Responder, handler, incoming: Incoming) -> None:
        msg = incoming.message
        key = (msg.conversation_id, msg.sender)
        try:
            if msg.performative is P.SUBSCRIBE:
                subscription = Subscription(self, responder, msg)
                responder.extra[key] = subscription
                reply = await handler(incoming, subscription)
            elif msg.performative is P.CANCEL:
                subscription = responder.extra.get(key)
                if handler is not None and subscription is not None:
                    await handler(subscription)
                reply = Reply(P.INFORM)
            elif handler is None:  # e.g. reject-proposal with no on_reject: nothing to say
                return
            else:
                reply = await handler(incoming)
        except Exception as error:  # noqa: BLE001 (a handler bug becomes a FIPA failure)
            self.log.exception("handler of %s failed", msg.performative)
            # After a cfp the table allows no failure: the responder refuses instead.
            answer = P.REFUSE if msg.performative is P.CFP else P.FAILURE
            reply = Reply(answer, error_content(f"internal error: {error}"), ERROR_ONTOLOGY)
        while reply is not None:
            await self._reply_in(responder, msg, reply.performative, reply.content,
                                 reply.ontology, reply.user_params)
            if reply.then is None:
                return
            try:
                reply = await reply.then()
            except Exception as error:  # noqa: BLE001
                self.log.exception("result of %s failed", msg.performative)
                reply = Reply(P.FAILURE, error_content(f"internal error: {error}"),
                              ERROR_ONTOLOGY)

    async def _reply_in(self, responder: _Responder, msg: AclMessage, performative: Performative,
                        content: Any, ontology: str | None, user_params=()) -> None:
        """Sends the reply to `msg` within its responder session (checked by the table)."""
        session = responder.sessions.get((msg.conversation_id, msg.sender))
        ontology_name = ontology or msg.ontology or responder.ontology
        text = content if isinstance(content, str) else self._encode(content, ontology_name)
        reply = msg.reply(performative, sender=self.address, content=text,
                          ontology=ontology_name if text else msg.ontology,
                          reply_with=new_id("w-") if performative is P.PROPOSE else "")
        if user_params:
            reply = reply.replace(user_params=tuple(user_params))
        if session is not None:
            move = session.sent(reply)
            self._log(move, reply, msg.sender, Side.RESPONDER)
            if not move.ok:
                raise AclError(f"{performative} is out of sequence here: {move.reason}")
        await self.send_acl(reply)

    def responder_state(self, responder: _Responder, conversation_id: str, peer: str) -> str:
        """The state of the responder session (conversation-id, peer), "" when unknown."""
        session = responder.sessions.get((conversation_id, peer))
        return session.state if session else ""
