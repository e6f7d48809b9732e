"""The SPADE side of serving a protocol: a behaviour over `ResponderSessions`, and the handles of
a subscription (the responder's `Subscription`, the initiator's `SubscriptionHandle`).

The sessions decide what is admitted and whether an answer is in sequence; the behaviour decodes
the content, runs the handler of the performative in its own task (a slow handler holds up no
other conversation) and sends the `Reply` chain it returns (`agree(then=...)`). A handler that
raises becomes a failure (after a cfp, where the table allows no failure, a refuse).
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Awaitable, Callable
from typing import TYPE_CHECKING, Any

from spade.behaviour import CyclicBehaviour

from magarro.ontology.errors import ERROR_ONTOLOGY, error_content
from magarro.ontology.language import ContentError
from magarro.platform import codec
from magarro.platform.acl import AclMessage, Performative as P
from magarro.platform.conversation_driver import execute
from magarro.platform.interaction import Incoming, Outcome, Reply
from magarro.platform.protocols.conversation import Actions, Agreed, Ended
from magarro.platform.protocols.dialogue import DialogueInitiator
from magarro.platform.protocols.responder import Admitted, ResponderSessions

if TYPE_CHECKING:
    from magarro.platform.agent import FipaAgent

__all__ = ["Responder", "Subscription", "SubscriptionHandle"]

DEFAULT_TIMEOUT = 10.0


class Responder(CyclicBehaviour):
    """Serves one protocol: one session per (conversation-id, initiator)."""

    def __init__(self, protocol: str, ontology: str, address: str,
                 handlers: dict[P, Callable[..., Awaitable[Any]]]) -> None:
        super().__init__()
        self.protocol, self.ontology, self.handlers = protocol, ontology, handlers
        self.conversations = ResponderSessions(protocol, address=address)
        self.table = self.conversations.table
        self.extra: dict[tuple[str, str], Subscription] = {}

    @property
    def sessions(self):
        return self.conversations.sessions

    async def run(self) -> None:
        spade_msg = await self.receive(timeout=1.0)
        if spade_msg is None:  # idle: end the sessions whose reply-by passed
            await execute(self.agent, self.conversations.expire(time.time()))
            return
        try:
            envelope = codec.from_spade(spade_msg)
        except codec.CodecError:
            return
        await self.respond(envelope)

    async def respond(self, envelope: codec.Envelope) -> None:
        admitted = self.conversations.receive(envelope.acl, time.time())
        for key in self.conversations.forgotten:
            self.extra.pop(key, None)
        self.conversations.forgotten.clear()
        if not isinstance(admitted, Admitted):
            await execute(self.agent, admitted)
            return
        await execute(self.agent, admitted.log)
        msg = admitted.msg
        if msg.performative is P.NOT_UNDERSTOOD:
            return
        try:
            content = self.agent._decode(msg, self.ontology)
        except ContentError as error:
            await self.reply(msg, P.NOT_UNDERSTOOD, error_content(str(error)), ERROR_ONTOLOGY)
            return
        self.agent.submit(self._run_handler(Incoming(msg, content, envelope.msg_id)))

    async def _run_handler(self, incoming: Incoming) -> None:
        msg = incoming.message
        key = (msg.conversation_id, msg.sender)
        handler = self.handlers.get(msg.performative)
        try:
            if msg.performative is P.SUBSCRIBE:
                subscription = self.extra[key] = Subscription(self.agent, self, msg)
                reply = await handler(incoming, subscription)
            elif msg.performative is P.CANCEL:
                subscription = self.extra.get(key)
                if handler is not None and subscription is not None:
                    await handler(subscription)
                reply = Reply(P.INFORM)
            elif handler is None:  # e.g. reject-proposal with no on_reject: nothing to say
                return
            else:
                reply = await handler(incoming)
        except Exception as error:  # noqa: BLE001 (a handler bug becomes a FIPA failure)
            self.agent.log.exception("handler of %s failed", msg.performative)
            answer = P.REFUSE if msg.performative is P.CFP else P.FAILURE
            reply = Reply(answer, error_content(f"internal error: {error}"), ERROR_ONTOLOGY)
        while reply is not None:
            await self.reply(msg, reply.performative, reply.content, reply.ontology,
                             reply.user_params)
            if reply.then is None:
                return
            try:
                reply = await reply.then()
            except Exception as error:  # noqa: BLE001
                self.agent.log.exception("result of %s failed", msg.performative)
                reply = Reply(P.FAILURE, error_content(f"internal error: {error}"),
                              ERROR_ONTOLOGY)

    async def reply(self, msg: AclMessage, performative: P, content: Any, ontology: str | None,
                    user_params=()) -> None:
        """Sends the answer to `msg` within its session (AclError when out of sequence)."""
        ontology_name = ontology or msg.ontology or self.ontology
        text = content if isinstance(content, str) else self.agent._encode(content, ontology_name)
        answer, log = self.conversations.reply(msg, performative, text, ontology_name,
                                               tuple(user_params))
        await execute(self.agent, log)
        await self.agent.send_acl(answer)


class Subscription:
    """The responder's side of one subscription: `await notify(content)` sends an inform."""

    def __init__(self, agent: FipaAgent, responder: Responder, opening: AclMessage) -> None:
        self.agent = agent
        self._responder = responder
        self.opening = opening
        self.subscriber = opening.sender
        self.key = (opening.conversation_id, opening.sender)

    @property
    def active(self) -> bool:
        return self._responder.conversations.state(*self.key) == "SUBSCRIBED"

    async def notify(self, content: Any, *, ontology: str | None = None) -> bool:
        """Sends one notification; False (nothing sent) when the subscription is not active."""
        if not self.active:
            return False
        await self._responder.reply(self.opening, P.INFORM, content, ontology)
        return True

    async def end(self, content: Any, *, ontology: str | None = None) -> bool:
        """Ends the subscription from this side with a failure saying why (the table's
        SUBSCRIBED -> FAILED); False (nothing sent) when it is not active."""
        if not self.active:
            return False
        await self._responder.reply(self.opening, P.FAILURE, content, ontology)
        return True


class SubscriptionHandle:
    """The initiator's side of one subscription, following its `DialogueInitiator`."""

    def __init__(self, dialogue: DialogueInitiator) -> None:
        self._dialogue = dialogue
        self.outcome: Outcome | None = None  # the agree/refuse answer, then how it ended
        self.active = False
        loop = asyncio.get_event_loop()
        self.answered: asyncio.Future = loop.create_future()  # agreed, first inform, or over
        self.cancelling: asyncio.Future = loop.create_future()  # set by cancel: wakes the driver
        self.ended: asyncio.Future = loop.create_future()

    def follow(self, event: Any) -> None:
        if isinstance(event, (Agreed, Ended)):
            self.outcome = event.outcome
        if isinstance(event, Ended) and not self.ended.done():
            self.ended.set_result(event.outcome)
        self.active = self._dialogue.active
        self.answer()

    def answer(self) -> None:
        if not self.answered.done():
            self.answered.set_result(None)

    def send_cancel(self, timeout: float) -> Actions:
        """The driver's answer to `cancelling`: the cancel to send (once)."""
        self.active = False
        self.cancelling = asyncio.get_event_loop().create_future()  # to wait on, never set
        return self._dialogue.cancel(time.time(), timeout)

    async def cancel(self, timeout: float = DEFAULT_TIMEOUT) -> Outcome:
        if self.active and not self.cancelling.done():
            self.cancelling.set_result(timeout)
        return await asyncio.shield(self.ended)
