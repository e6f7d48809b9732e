"""The initiator of fipa-contract-net (and its iterated form) as one object, both phases.

As in JADE: one `Session` per responder, a reply routed by its in-reply-to to the session of
the cfp (or accept) it answers (by its sender when in-reply-to is empty), and the earliest
pending reply-by as the deadline. Phases:

    collecting: cfp sent to every responder of the round; propose | refuse | not-understood,
                until all answered or the reply-by passed (the rest are silent) -> ProposalsDue
    deciding:   waiting for `decide(decision)`: accepted JIDs, a mapping JID -> accept content,
                or (iterated) an `Iterate` for another round
    results:    inform | failure from each accepted responder (ResultIn), until all came or
                the result timeout passed (the rest are unfinished) -> Ended(ContractNetOutcome)
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

from magarro.ontology.errors import ERROR_ONTOLOGY, error_content
from magarro.ontology.language import ContentError
from magarro.platform.acl import AclError, AclMessage, Performative as P, new_id
from magarro.platform.interaction import ContractNetOutcome, Incoming, Iterate, Proposal
from magarro.platform.protocols import contract_net, table_for
from magarro.platform.protocols.conversation import (
    NONE, Actions, Decode, Ended, ProposalsDue, ResultIn, bare, logged, not_understood, utc_at,
)
from magarro.platform.protocols.table import Session, Side

__all__ = ["ContractNetInitiator"]

I = Side.INITIATOR


class ContractNetInitiator:
    def __init__(self, *, sender: str, responders: Sequence[str], conversation_id: str,
                 ontology: str, decode: Decode, encode: Callable[[Any], str],
                 deadline: float, result_timeout: float, iterated: bool = False,
                 max_rounds: int = 5) -> None:
        self.responders = tuple(dict.fromkeys(responders))
        if not self.responders:
            raise AclError("contract net needs at least one responder")
        self.protocol = contract_net.ITERATED_NAME if iterated else contract_net.NAME
        self.table = table_for(self.protocol)
        self.sender, self.conversation_id, self.ontology = sender, conversation_id, ontology
        self.decode, self.encode = decode, encode
        self.deadline_s, self.result_timeout_s = deadline, result_timeout
        self.iterated, self.max_rounds = iterated, max_rounds
        self.sessions = {bare(r): Session(self.table, I) for r in self.responders}
        self.by_reply_with: dict[str, str] = {}  # reply-with we sent -> responder
        self.last: dict[str, AclMessage] = {}    # last message we sent each responder
        self.phase = "idle"
        self.round = 0
        self.waiting: set[str] = set()
        self.round_proposals: dict[str, Proposal] = {}
        self.proposals: dict[str, Proposal] = {}
        self.accepted: tuple[str, ...] = ()
        self.results: dict[str, Incoming] = {}
        self.failures: dict[str, Incoming] = {}
        self.refused: list[str] = []
        self.not_understood: list[str] = []
        self.silent: list[str] = []
        self.wake_at: float | None = None
        self.outcome: ContractNetOutcome | None = None

    # -- sending ---------------------------------------------------------------------------

    def _send(self, to: str, msg: AclMessage) -> Actions:
        move = self.sessions[to].sent(msg)
        if not move.ok:
            raise AclError(f"{msg.performative} to {to} is out of sequence: {move.reason}")
        self.last[to] = msg
        if msg.reply_with:
            self.by_reply_with[msg.reply_with] = to
        return logged(move, msg, to, I) + Actions(send=(msg,))

    def start(self, content: Any, now: float) -> Actions:
        return self._round(content, self.responders, now)

    def _round(self, content: Any, to: Sequence[str], now: float) -> Actions:
        self.round += 1
        self.phase = "collecting"
        self.wake_at = now + self.deadline_s
        self.waiting = {bare(r) for r in to}
        self.round_proposals = {}
        text = self.encode(content)
        actions = NONE
        for r in to:
            cfp = AclMessage(performative=P.CFP, sender=self.sender, receivers=(r,), content=text,
                             ontology=self.ontology, protocol=self.protocol,
                             conversation_id=self.conversation_id, reply_with=new_id("w-"),
                             reply_by=utc_at(self.wake_at))
            actions += self._send(bare(r), cfp)
        return actions

    def _answer(self, to: str, accept: bool, content: Any = None) -> Actions:
        proposal = self.round_proposals[to].message
        text = proposal.content if content is None else self.encode(content)
        answer = proposal.reply(P.ACCEPT_PROPOSAL if accept else P.REJECT_PROPOSAL,
                                sender=self.sender, content=text, reply_with=new_id("w-"))
        return self._send(to, answer)

    # -- receiving -------------------------------------------------------------------------

    def _session_of(self, msg: AclMessage) -> str | None:
        who = self.by_reply_with.get(msg.in_reply_to) if msg.in_reply_to else bare(msg.sender)
        return who if who == bare(msg.sender) and who in self.sessions else None

    def on_message(self, msg: AclMessage, now: float, msg_id: str = "") -> Actions:
        who = self._session_of(msg)
        if who is None:
            reason = "not a responder of this cfp" if bare(msg.sender) not in self.sessions \
                else f"in-reply-to {msg.in_reply_to!r} answers nothing sent to {msg.sender}"
            return not_understood(msg, self.sender, reason)
        session = self.sessions[who]
        move = session.received(msg, now)
        actions = logged(move, msg, msg.sender, I)
        if not move.ok:
            return actions + not_understood(msg, self.sender, move.reason)
        if self.phase == "collecting":
            return actions + self._collect(who, msg, msg_id)
        if self.phase == "results":
            return actions + self._result(who, msg, msg_id)
        return actions

    def _collect(self, who: str, msg: AclMessage, msg_id: str) -> Actions:
        self.waiting.discard(who)
        actions = NONE
        if msg.performative is P.PROPOSE:
            try:
                self.round_proposals[who] = Proposal(msg.sender, msg, self.decode(msg))
            except ContentError as error:
                answer = msg.reply(P.NOT_UNDERSTOOD, sender=self.sender,
                                   content=error_content(str(error)), ontology=ERROR_ONTOLOGY)
                self.sessions[who].sent(answer)
                self.not_understood.append(msg.sender)
                actions = Actions(send=(answer,))
        elif msg.performative is P.REFUSE:
            self.refused.append(msg.sender)
        else:
            self.not_understood.append(msg.sender)
        return actions + (self._due() if not self.waiting else NONE)

    def _due(self) -> Actions:
        self.phase, self.wake_at = "deciding", None
        self.proposals.update(self.round_proposals)
        return Actions(events=(ProposalsDue(tuple(self.round_proposals.values()), self.round),))

    def _result(self, who: str, msg: AclMessage, msg_id: str) -> Actions:
        self.waiting.discard(who)
        if msg.performative is P.NOT_UNDERSTOOD:
            self.not_understood.append(msg.sender)
            return self._finish_if_all_in()
        try:
            value = self.decode(msg)
        except ContentError:
            value = None
        incoming = Incoming(msg, value, msg_id)
        (self.results if msg.performative is P.INFORM else self.failures)[msg.sender] = incoming
        return Actions(events=(ResultIn(incoming),)) + self._finish_if_all_in()

    # -- the decision and the clock --------------------------------------------------------

    def decide(self, decision: Any, now: float) -> Actions:
        """The evaluator's answer to `ProposalsDue`."""
        if self.phase != "deciding":
            raise AclError(f"no decision is due (phase {self.phase})")
        actions = NONE
        proposers = tuple(self.round_proposals)
        if isinstance(decision, Iterate) and self.iterated and self.round < self.max_rounds:
            wanted = {bare(r) for r in decision.to} or set(proposers)
            next_to = tuple(r for r in proposers if r in wanted)
            for r in proposers:
                if r not in next_to:
                    actions += self._answer(r, False)
            if next_to:
                return actions + self._round(decision.content, next_to, now)
            self.accepted = ()
        else:
            chosen = () if isinstance(decision, Iterate) else tuple(decision or ())
            self.accepted = tuple(r for r in dict.fromkeys(bare(c) for c in chosen)
                                  if r in self.round_proposals)
            awarded = decision if isinstance(decision, Mapping) else {}
            awarded = {bare(k): v for k, v in awarded.items()}
            for r in proposers:
                actions += self._answer(r, r in self.accepted, awarded.get(r))
        self.phase, self.waiting = "results", set(self.accepted)
        self.wake_at = now + self.result_timeout_s
        return actions + self._finish_if_all_in()

    def on_timeout(self, now: float) -> Actions:
        if self.wake_at is None or now < self.wake_at:
            return NONE
        actions = NONE
        for r in sorted(self.waiting):
            actions += logged(self.sessions[r].timeout(), self.last[r], r, I)
        if self.phase == "collecting":
            self.silent.extend(sorted(self.waiting))
            self.waiting = set()
            return actions + self._due()
        unfinished = tuple(sorted(self.waiting))
        self.waiting = set()
        return actions + self._finish(unfinished)

    def _finish_if_all_in(self) -> Actions:
        return self._finish(()) if self.phase == "results" and not self.waiting else NONE

    def _finish(self, unfinished: tuple[str, ...]) -> Actions:
        self.phase, self.wake_at = "over", None
        self.outcome = ContractNetOutcome(
            conversation_id=self.conversation_id, proposals=self.proposals,
            accepted=self.accepted, results=self.results, failures=self.failures,
            refused=tuple(self.refused), not_understood=tuple(self.not_understood),
            silent=tuple(self.silent), unfinished=unfinished, rounds=self.round)
        return Actions(events=(Ended(self.outcome),))
