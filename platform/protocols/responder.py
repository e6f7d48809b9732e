"""The responder side of every protocol: one `Session` per (conversation-id, initiator).

`receive(msg, now)` either admits the message (the driver decodes it and runs the handler of its
performative) or returns the not-understood to send: a performative that opens nothing, a
conversation without an id, a reused conversation-id, or a move out of sequence. `reply(...)`
builds the answer to an admitted message and checks it against the session (an answer the
table forbids raises AclError: a handler bug, not something to send). `expire(now)` ends the
sessions whose own reply-by passed unanswered (the table's responder-side TIMEOUT). Finished
sessions are kept (up to `memory`) so that a reused conversation-id is still recognised.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

from magarro.platform.acl import AclError, AclMessage, Performative as P, new_id
from magarro.platform.protocols import table_for
from magarro.platform.protocols.conversation import Actions, logged, not_understood
from magarro.platform.protocols.table import Session, Side

__all__ = ["Admitted", "ResponderSessions"]

R = Side.RESPONDER
RESPONDER_MEMORY = 4096


@dataclass(frozen=True, slots=True)
class Admitted:
    """`msg` moved its session; the driver runs the handler of its performative."""

    msg: AclMessage
    key: tuple[str, str]
    log: Actions


class ResponderSessions:
    def __init__(self, protocol: str, *, address: str, memory: int = RESPONDER_MEMORY) -> None:
        self.protocol = protocol
        self.table = table_for(protocol)
        self.address = address
        self.memory = memory
        self.sessions: OrderedDict[tuple[str, str], Session] = OrderedDict()
        self.forgotten: list[tuple[str, str]] = []  # keys dropped by the memory bound, for extras

    def state(self, conversation_id: str, peer: str) -> str:
        session = self.sessions.get((conversation_id, peer))
        return session.state if session else ""

    def receive(self, msg: AclMessage, now: float) -> Admitted | Actions:
        key = (msg.conversation_id, msg.sender)
        session = self.sessions.get(key)
        opening = msg.performative in self.table.opening
        # In iterated contract net a new cfp in PROPOSED is the next round, not a new dialogue.
        if opening and session is not None and session.state != "PROPOSED":
            return not_understood(msg, self.address,
                                  f"conversation-id {msg.conversation_id!r} is already in use")
        if session is None:
            if not opening or not msg.conversation_id:
                return not_understood(msg, self.address, (
                    f"{msg.performative} opens no {self.protocol} conversation"
                    if msg.conversation_id else "a conversation needs a conversation-id"))
            session = self.sessions[key] = Session(self.table, R)
            while len(self.sessions) > self.memory:
                self.forgotten.append(self.sessions.popitem(last=False)[0])
        move = session.received(msg, now)
        log = logged(move, msg, msg.sender, R)
        if not move.ok:
            return log + not_understood(msg, self.address, move.reason)
        return Admitted(msg, key, log)

    def reply(self, msg: AclMessage, performative: P, content: str, ontology: str,
              user_params: tuple[tuple[str, str], ...] = (),
              reply_by: Any = None) -> tuple[AclMessage, Actions]:
        """The answer to `msg`, moved through its session; AclError when out of sequence."""
        answer = msg.reply(performative, sender=self.address, content=content,
                           ontology=ontology if content else msg.ontology,
                           reply_with=new_id("w-") if performative is P.PROPOSE else "",
                           reply_by=reply_by)
        if user_params:
            answer = answer.replace(user_params=tuple(user_params))
        session = self.sessions.get((msg.conversation_id, msg.sender))
        if session is None:
            return answer, Actions()
        move = session.sent(answer)
        if not move.ok:
            raise AclError(f"{performative} is out of sequence here: {move.reason}")
        return answer, logged(move, answer, msg.sender, R)

    def expire(self, now: float) -> Actions:
        """Times out every session whose reply-by (of what this side sent last) passed."""
        actions = Actions()
        for (conversation_id, peer), session in self.sessions.items():
            limit = session.deadline.get(R)
            if limit is not None and now > limit and not session.done:
                move = session.timeout(R)
                if move.ok:
                    actions += Actions(log=((True, move.log_line(conversation_id, R, peer)),))
        return actions
