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
- Flow control on what comes over XMPP (`magarro.platform.intake`).
- Initiator helpers, each a conversation object of `magarro.platform.protocols` (pure: fed
  messages and clock values) run by one SPADE behaviour (`magarro.platform.conversation_driver`):
  `await request(to, content, ontology=, timeout=, agree_timeout=None) -> Outcome`,
  `await query(to, content, ontology=, ref=True, timeout=) -> Outcome`,
  `await contract_net(cfp_to, content, ontology=, evaluate=, deadline=, result_timeout=,
  iterated=False) -> ContractNetOutcome` (`evaluate(list[Proposal]) -> accepted JIDs | Iterate`),
  `await subscribe(to, content, ontology=, on_inform=, timeout=) -> SubscriptionHandle`
  (`.outcome`, `.active`, `await .cancel()`).
- Responder registration (`magarro.platform.responder_driver`): `serve_requests(ontology,
  handler)`, `serve_queries(ontology, handler)`, `serve_contract_net(ontology, on_cfp,
  on_accept, on_reject=None)`, `serve_subscriptions(ontology, on_subscribe, on_cancel=None)`
  (handlers get an `Incoming` and return a `Reply`, see `magarro.platform.interaction`; a
  subscription handler also gets the `Subscription`). Content that does not decode, an unknown
  ontology, an out-of-sequence performative and a reused conversation-id get not-understood
  with the reason; a handler that raises gets failure.
- Unique conversation-ids and per-receiver reply-with; responders echo in-reply-to. One log
  line per state change: `conv=7f3a role=initiator CFP_SENT -> PROPOSED propose
  peer=render-3` (logger `magarro.agent.<name>`).
- SPADE's `agent.traces` is bounded to `TRACE_KEEP` messages (SPADE keeps 1000 with bodies).

The trace recorder is `TraceRecorder.from_env()` (`$MAGARRO_TRACE`) unless `recorder=` is given.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Awaitable, Callable, Sequence
from datetime import datetime, timedelta, timezone
from typing import Any

from spade.agent import Agent
from spade.template import Template
from spade.trace import TraceStore

from magarro.platform import codec
from magarro.platform.acl import AclError, AclMessage, Performative, new_id
from magarro.platform.conversation_driver import Conversation, drive
from magarro.platform.flow_control import FlowControl
from magarro.platform.intake import CatchAll, FlowControlledIntake
from magarro.platform.interaction import (
    ContractNetOutcome, Incoming, Outcome, Proposal, Reply, decode_content, encode_content,
)
from magarro.platform.protocols import contract_net, query, request, subscribe
from magarro.platform.protocols.contract_net_initiator import ContractNetInitiator
from magarro.platform.protocols.conversation import Notified, ProposalsDue, ResultIn
from magarro.platform.protocols.dialogue import DialogueInitiator
from magarro.platform.responder_driver import Responder, Subscription, SubscriptionHandle
from magarro.platform.tracing import TraceRecorder

__all__ = ["FipaAgent", "Subscription", "SubscriptionHandle"]

P = Performative
TRACE_KEEP = 100
DEFAULT_TIMEOUT = 10.0


def _utc_in(seconds: float) -> datetime:
    return datetime.now(timezone.utc) + timedelta(seconds=seconds)


async def _call(callback: Callable[..., Any] | None, *args: Any) -> Any:
    result = callback(*args) if callback is not None else None
    return await result if asyncio.iscoroutine(result) else result


class FipaAgent(FlowControlledIntake, Agent):
    """A SPADE agent speaking FIPA ACL: codec, tracing, catch-all, protocol helpers."""

    def __init__(self, jid: str, password: str, *, port: int = 5222,
                 verify_security: bool = False, recorder: TraceRecorder | None = None) -> None:
        super().__init__(jid, password, port=port, verify_security=verify_security)
        self.traces = TraceStore(size=TRACE_KEEP)
        self.recorder = recorder if recorder is not None else TraceRecorder.from_env()
        self.log = logging.getLogger(f"magarro.agent.{self.jid.user}")
        self.catch_all = CatchAll()
        self.add_behaviour(self.catch_all)
        self.flow = FlowControl.from_env()
        self._releasing: asyncio.Future | None = None

    @property
    def address(self) -> str:
        """This agent's bare JID, the `sender` of what it sends."""
        return str(self.jid.bare)

    # -- sending and routing ----------------------------------------------------------------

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
        conversations = [b for b in matched if isinstance(b, Conversation)]
        responders = [b for b in matched if isinstance(b, Responder)]
        targets = conversations[:1] or responders[:1] or matched or [self.catch_all]
        return [self.submit(b.enqueue(msg)) for b in targets]

    _decode = staticmethod(decode_content)
    _encode = staticmethod(encode_content)

    # -- initiators ------------------------------------------------------------------------

    async def _initiate(self, runner: Callable[[Conversation], Awaitable[Any]],
                        conversation_id: str) -> Any:
        behaviour = Conversation(runner)
        self.add_behaviour(behaviour, Template(metadata={codec.CONVERSATION_ID: conversation_id}))
        return await behaviour.result

    def _opening(self, performative: P, to: str, content: Any, ontology: str, protocol: str,
                 timeout: float, user_params=()) -> AclMessage:
        return AclMessage(performative=performative, sender=self.address, receivers=(to,),
                          content=self._encode(content, ontology), ontology=ontology,
                          protocol=protocol, conversation_id=new_id("c-"),
                          reply_with=new_id("w-"), reply_by=_utc_in(timeout),
                          user_params=tuple(user_params))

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
        opening = self._opening(performative, to, content, ontology, protocol, timeout,
                                user_params)
        agree_by = None if agree_timeout is None else time.time() + agree_timeout
        dialogue = DialogueInitiator(opening, decode=lambda m: self._decode(m, ontology),
                                     agree_by=agree_by)

        async def run(conv: Conversation) -> Outcome:
            return await drive(self, conv, dialogue, dialogue.start())

        return await self._initiate(run, opening.conversation_id)

    async def query(self, to: str, content: Any, *, ontology: str, ref: bool = True,
                    timeout: float = DEFAULT_TIMEOUT) -> Outcome:
        """Runs fipa-query: query-ref (`ref=True`) or query-if."""
        return await self.request(to, content, ontology=ontology, timeout=timeout,
                                  performative=P.QUERY_REF if ref else P.QUERY_IF)

    async def subscribe(self, to: str, content: Any, *, ontology: str,
                        on_inform: Callable[[Incoming], Any] | None = None,
                        timeout: float = DEFAULT_TIMEOUT) -> SubscriptionHandle:
        """Runs fipa-subscribe with `to`; returns once it is agreed (or ended). Each
        notification goes to `on_inform`; `await handle.cancel()` ends it."""
        opening = self._opening(P.SUBSCRIBE, to, content, ontology, subscribe.NAME, timeout)
        dialogue = DialogueInitiator(opening, decode=lambda m: self._decode(m, ontology))
        handle = SubscriptionHandle(dialogue)

        async def on_event(event) -> None:
            handle.follow(event)
            if isinstance(event, Notified):
                await _call(on_inform, event.incoming)

        async def run(conv: Conversation) -> Outcome:
            try:
                return await drive(self, conv, dialogue, dialogue.start(), on_event,
                                   interrupt=lambda: handle.cancelling,
                                   on_interrupt=handle.send_cancel)
            finally:
                handle.answer()

        finished = asyncio.ensure_future(self._initiate(run, opening.conversation_id))
        await asyncio.wait({finished, handle.answered}, return_when=asyncio.FIRST_COMPLETED)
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
        initiator = ContractNetInitiator(
            sender=self.address, responders=cfp_to, conversation_id=new_id("c-"),
            ontology=ontology, decode=lambda m: self._decode(m, ontology),
            encode=lambda c: self._encode(c, ontology), deadline=deadline,
            result_timeout=result_timeout, iterated=iterated, max_rounds=max_rounds)

        async def on_event(event):
            if isinstance(event, ProposalsDue):
                decision = await _call(evaluate, list(event.proposals))
                return initiator.decide(decision, time.time())
            if isinstance(event, ResultIn):
                await _call(on_result, event.incoming)
            return None

        async def run(conv: Conversation) -> ContractNetOutcome:
            return await drive(self, conv, initiator, initiator.start(content, time.time()),
                               on_event)

        return await self._initiate(run, initiator.conversation_id)

    # -- responders ------------------------------------------------------------------------

    def serve(self, protocol: str, ontology: str,
              handlers: dict[Performative, Callable[..., Awaitable[Any]]]) -> Responder:
        """Serves `protocol`: `handlers` maps each initiator performative to its handler."""
        responder = Responder(protocol, ontology, self.address, handlers)
        self.add_behaviour(responder, Template(metadata={codec.PROTOCOL: protocol}))
        return responder

    def serve_requests(self, ontology: str,
                       handler: Callable[[Incoming], Awaitable[Reply]]) -> Responder:
        return self.serve(request.NAME, ontology, {P.REQUEST: handler})

    def serve_queries(self, ontology: str,
                      handler: Callable[[Incoming], Awaitable[Reply]]) -> Responder:
        return self.serve(query.NAME, ontology, {P.QUERY_IF: handler, P.QUERY_REF: handler})

    def serve_contract_net(self, ontology: str, on_cfp: Callable[[Incoming], Awaitable[Reply]],
                           on_accept: Callable[[Incoming], Awaitable[Reply]],
                           on_reject: Callable[[Incoming], Awaitable[None]] | None = None,
                           *, iterated: bool = False) -> Responder:
        handlers = {P.CFP: on_cfp, P.ACCEPT_PROPOSAL: on_accept}
        if on_reject is not None:
            handlers[P.REJECT_PROPOSAL] = on_reject
        name = contract_net.ITERATED_NAME if iterated else contract_net.NAME
        return self.serve(name, ontology, handlers)

    def serve_subscriptions(self, ontology: str,
                            on_subscribe: Callable[[Incoming, Subscription], Awaitable[Reply]],
                            on_cancel: Callable[[Subscription], Awaitable[None]] | None = None
                            ) -> Responder:
        """`on_subscribe(incoming, subscription)` answers agree (keep `subscription` and
        `await subscription.notify(term)` later) or refuse."""
        handlers: dict = {P.SUBSCRIBE: on_subscribe}
        if on_cancel is not None:
            handlers[P.CANCEL] = on_cancel
        return self.serve(subscribe.NAME, ontology, handlers)

    def responder_state(self, responder: Responder, conversation_id: str, peer: str) -> str:
        """The state of the responder session (conversation-id, peer), "" when unknown."""
        return responder.conversations.state(conversation_id, peer)
