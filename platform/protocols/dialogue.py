"""The initiator of a one-peer conversation: fipa-request, fipa-query and fipa-subscribe.

One `Session` on the protocol's table. The deadline is the opening's reply-by (the whole
conversation must end by then); `agree_by` optionally bounds the first answer sooner, so a
long result timeout is never spent waiting on an agent that is not there. A subscription has no
deadline once agreed; `cancel` sends cancel with its own reply-by. A message out of sequence,
from another party, or in reply to something else is answered not-understood and changes
nothing; content that does not decode is answered not-understood and ends the conversation.
"""

from __future__ import annotations

from magarro.ontology.errors import ERROR_ONTOLOGY
from magarro.ontology.language import ContentError
from magarro.platform.acl import AclError, AclMessage, Performative as P, new_id
from magarro.platform.interaction import Incoming, Outcome
from magarro.platform.protocols import subscribe, table_for
from magarro.platform.protocols.conversation import (
    NONE, Actions, Agreed, Decode, Ended, Notified, bare, logged, not_understood, utc_at,
)
from magarro.platform.protocols.table import Session, Side

__all__ = ["DialogueInitiator"]

I = Side.INITIATOR


def _kind(state: str) -> str:
    return state.lower().replace("_", "-")


class DialogueInitiator:
    def __init__(self, opening: AclMessage, *, decode: Decode, agree_by: float | None = None,
                 msg_id: str = "") -> None:
        if opening.reply_by is None or len(opening.receivers) != 1:
            raise AclError("a dialogue opens with a reply-by and to exactly one receiver")
        self.opening = opening
        self.peer = opening.receivers[0]
        self.session = Session(table_for(opening.protocol), I)
        self.decode = decode
        self.deadline: float | None = opening.reply_by.timestamp()
        self.agree_by = agree_by if agree_by is not None and agree_by < self.deadline else None
        self.agreed = False
        self.outcome: Outcome | None = None
        self._last = opening

    @property
    def subscription(self) -> bool:
        return self.opening.protocol == subscribe.NAME

    @property
    def active(self) -> bool:
        return self.session.state == "SUBSCRIBED"

    @property
    def wake_at(self) -> float | None:
        """When `on_timeout` must be called (None: nothing to wait for, or over)."""
        if self.outcome is not None:
            return None
        if self.agree_by is not None and not self.agreed:
            return self.agree_by
        return self.deadline

    def start(self) -> Actions:
        return self._sent(self.opening)

    def _sent(self, msg: AclMessage) -> Actions:
        move = self.session.sent(msg)
        if not move.ok:
            raise AclError(f"{msg.performative} cannot be sent here: {move.reason}")
        self._last = msg
        return logged(move, msg, self.peer, I) + Actions(send=(msg,))

    def _end(self, kind: str, message: AclMessage | None = None, content=None,
             reason: str = "") -> Actions:
        self.outcome = Outcome(kind, message, content, self.agreed, reason)
        return Actions(events=(Ended(self.outcome),))

    def on_timeout(self, now: float) -> Actions:
        wake = self.wake_at
        if wake is None or now < wake:
            return NONE
        first = self.agree_by is not None and not self.agreed
        move = self.session.timeout()
        reason = "no agree nor any answer in time: not taking part" if first \
            else "no answer before the deadline"
        return logged(move, self._last, self.peer, I) + self._end("timed-out", reason=reason)

    def on_message(self, msg: AclMessage, now: float, msg_id: str = "") -> Actions:
        me = self.opening.sender
        if self.outcome is not None:
            return not_understood(msg, me, f"the conversation is over ({self.session.state})")
        if bare(msg.sender) != bare(self.peer):
            return not_understood(msg, me, "not a party of this conversation")
        move = self.session.received(msg, now)
        done = logged(move, msg, msg.sender, I)
        if not move.ok:
            return done + not_understood(msg, me, move.reason)
        try:
            content = self.decode(msg)
        except ContentError as error:
            answer = not_understood(msg, me, str(error))
            for reply in answer.send:
                self.session.sent(reply)
            return done + answer + self._end("not-understood", msg, None, str(error))
        if msg.performative is P.AGREE:
            self.agreed = True
            if self.subscription:
                self.deadline = None  # notifications have no deadline
            return done + Actions(events=(Agreed(Outcome("agreed", msg, content, True)),))
        if self.active:  # a notification (the first one agrees implicitly)
            self.deadline = None
            return done + Actions(events=(Notified(Incoming(msg, content, msg_id)),))
        if self.session.done:
            reason = content.reason if msg.ontology == ERROR_ONTOLOGY and content else ""
            return done + self._end(_kind(self.session.state), msg, content, reason)
        return done

    def cancel(self, now: float, timeout: float) -> Actions:
        """Sends cancel (with reply-by `now + timeout`); the answer ends the conversation."""
        if self.outcome is not None:
            return NONE
        cancel = self.opening.replace(performative=P.CANCEL, content="",
                                      reply_with=new_id("w-"), reply_by=utc_at(now + timeout))
        self.deadline, self.agree_by = now + timeout, None
        return self._sent(cancel)
