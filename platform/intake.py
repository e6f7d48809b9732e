"""How messages enter an agent: flow control on what comes over XMPP, and the catch-all.

Messages from XMPP pass a per-sender token bucket (`magarro.platform.flow_control`) before
`dispatch`: a flooding sender waits in its own bounded backlog, so that others are served at
once, and beyond the backlog its messages are dropped with one not-understood now and then.
Agents of this process (in-process delivery) have no limit. The catch-all gets every message no
conversation, responder or user behaviour takes, and answers not-understood with the reason.
"""

from __future__ import annotations

import asyncio
import time

from spade.behaviour import CyclicBehaviour
from spade.message import Message

from magarro.ontology.errors import ERROR_ONTOLOGY, error_content
from magarro.platform import codec
from magarro.platform.acl import AclError, AclMessage, Performative as P
from magarro.platform.protocols import PROTOCOLS

__all__ = ["CatchAll", "FlowControlledIntake", "unrouted_reason"]


class CatchAll(CyclicBehaviour):
    """Gets every message nothing else takes, and answers not-understood."""

    async def run(self) -> None:
        spade_msg = await self.receive(timeout=1.0)
        if spade_msg is not None:
            await self.agent._not_understood_raw(spade_msg, unrouted_reason(self.agent, spade_msg))


def unrouted_reason(agent, spade_msg) -> str:
    try:
        acl = codec.from_spade(spade_msg).acl
    except codec.CodecError as error:
        return str(error)
    table = PROTOCOLS.get(acl.protocol)
    if acl.conversation_id and table is not None and acl.performative not in table.opening:
        return (f"no open conversation {acl.conversation_id!r} here for {acl.performative}"
                " (it ended, timed out, or never existed): out of sequence")
    return (f"{agent.address} serves no {acl.protocol or 'protocol-less'} "
            f"{acl.performative} (ontology {acl.ontology or 'none'})")


class FlowControlledIntake:
    """Mixed into `FipaAgent` (before SPADE's `Agent`, whose `_message_received` it replaces)."""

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
