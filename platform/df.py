"""The Directory Facilitator (yellow pages): an agent in its own right, reached only through ACL.

Protocols: fipa-request (responder) with the fipa-agent-management ontology: `register`,
`deregister`, `modify` (also renews the lease), `search` (with `search-constraints`, e.g.
max-results); fipa-subscribe (responder): the `subscribe` content is a `search`, and every
later registration, modification or removal of a matching entry is sent as an `inform` with a
`df-notification`.

State: the `YellowPages` table (magarro.platform.directory: all policy lives there, pure) and the
open subscriptions. A sweeper removes entries whose lease ran out and notifies subscribers.
Entries also end with their owner's presence: an owner that sent the DF directed presence
(membership does, after registering) and whose session ends (`unavailable`, sent by the server)
loses its entries at once, and its subscriptions with them (a subscriber sends directed presence
too: `magarro.agents.render_directory`); leases are capped at `max_lease` for owners that never
tell.

Answers follow SC00023: `inform` `done` (with the entry as held, its granted lease and
`lease-expires`), `inform` `result` for a search; `refuse` for unauthorised, missing-parameter,
unrecognised-value, unsupported-function; `failure` for already-registered, not-registered,
internal-error; in each case a `failure-reason` term.

Only the agent itself (the request's sender) may modify or deregister its entry; the AMS is
trusted to deregister the entries of agents that are gone. The sender is what the XMPP server
says: both servers stamp it with the authenticated account (magarro.platform.xmpp_server).
With an `admission` check (the AMS), the DF acts only for admitted agents: anyone else's
request or subscription is refused `unauthorised` (magarro.platform.admission).
"""

from __future__ import annotations

import time

from spade.behaviour import PeriodicBehaviour

from magarro.ontology.agent_management import (
    ONTOLOGY_NAME, DfAgentDescription, DfNotification, Deregister, Done, Failed, FailureReason,
    Modify, NotificationEvent, Register, Result, Search,
)
from magarro.platform.admission import AdmissionCheck, Everyone, not_admitted
from magarro.platform.agent import FipaAgent, Subscription
from magarro.platform.directory import MAX_LEASE_S, DirectoryRefusal, YellowPages, bare, matches
from magarro.platform.interaction import Incoming, Reply, agree, failure, inform, refuse

_REFUSALS = {FailureReason.UNAUTHORISED, FailureReason.MISSING_PARAMETER,
             FailureReason.UNRECOGNISED_VALUE, FailureReason.UNSUPPORTED_FUNCTION}


def answer_refusal(refusal: DirectoryRefusal) -> Reply:
    """FIPA's split: refuse before acting (not allowed, malformed), failure when acting failed."""
    content = Failed(reason=refusal.reason, detail=refusal.detail)
    return refuse(content) if refusal.reason in _REFUSALS else failure(content)


def _unauthorised(sender: str, action: str) -> Reply:
    return refuse(Failed(reason=FailureReason.UNAUTHORISED, detail=not_admitted(sender, action)))


def unsupported(what: str) -> Reply:
    return refuse(Failed(reason=FailureReason.UNSUPPORTED_FUNCTION, detail=what))


class _LeaseSweeper(PeriodicBehaviour):
    async def run(self) -> None:
        await self.agent.expire_leases()


class DfAgent(FipaAgent):
    """The platform's DF. `trusted`: JIDs (the AMS) allowed to act on any entry."""

    def __init__(self, jid: str, password: str, *, port: int = 5222, trusted=(),
                 default_lease: float = 60.0, max_lease: float = MAX_LEASE_S,
                 sweep_period: float = 0.25, admission: AdmissionCheck | None = None,
                 **kwargs) -> None:
        super().__init__(jid, password, port=port, **kwargs)
        self.admission: AdmissionCheck = admission or Everyone()
        self.pages = YellowPages(trusted=frozenset(bare(j) for j in trusted),
                                 default_lease=default_lease, max_lease=max_lease)
        self.subscriptions: dict[tuple[str, str], tuple[Subscription, DfAgentDescription]] = {}
        self.sweep_period = sweep_period

    async def setup(self) -> None:
        self.serve_requests(ONTOLOGY_NAME, self.on_request)
        self.serve_subscriptions(ONTOLOGY_NAME, self.on_subscribe, self.on_cancel)
        self.add_behaviour(_LeaseSweeper(period=self.sweep_period))
        if self.client is not None:
            self.client.add_event_handler("presence_unavailable", self._on_unavailable)

    def _on_unavailable(self, presence) -> None:
        name = str(presence["from"].bare)
        for key, (subscription, _) in list(self.subscriptions.items()):
            if bare(subscription.subscriber) == name:   # its notifications would go nowhere
                self.subscriptions.pop(key, None)
        if name in self.pages.entries:
            self.log.info("presence unavailable: %s; its entry ends", name)
            self.submit(self._remove((name,)))

    async def on_request(self, incoming: Incoming) -> Reply:
        sender, now, wall = incoming.sender, time.monotonic(), time.time()
        if not self.admission.admitted(sender):
            return _unauthorised(sender, f"{type(incoming.content).__name__.lower()} at the DF")
        try:
            match incoming.content:
                case Register(description=DfAgentDescription() as d):
                    self.pages, entry = self.pages.register(sender, d, now=now, wall_now=wall)
                    await self._notify(NotificationEvent.REGISTERED, entry)
                    return inform(Done(action="register", description=entry))
                case Modify(description=DfAgentDescription() as d):
                    self.pages, entry = self.pages.modify(sender, d, now=now, wall_now=wall)
                    await self._notify(NotificationEvent.MODIFIED, entry)
                    return inform(Done(action="modify", description=entry))
                case Deregister(description=DfAgentDescription() as d):
                    self.pages, entry = self.pages.deregister(sender, d)
                    await self._notify(NotificationEvent.DEREGISTERED, entry)
                    return inform(Done(action="deregister", description=entry))
                case Search(description=DfAgentDescription() as template, constraints=c):
                    return inform(Result(items=self.pages.search(template, c)))
                case Register() | Modify() | Deregister() | Search():
                    return refuse(Failed(reason=FailureReason.UNRECOGNISED_VALUE,
                                         detail="the DF holds df-agent-descriptions"))
                case _:
                    return unsupported(f"the DF does not serve {type(incoming.content).__name__}"
                                       " requests")
        except DirectoryRefusal as refusal:
            return answer_refusal(refusal)

    async def on_subscribe(self, incoming: Incoming, subscription: Subscription) -> Reply:
        if not self.admission.admitted(incoming.sender):
            return _unauthorised(incoming.sender, "subscribe to the DF")
        match incoming.content:
            case Search(description=DfAgentDescription() as template):
                self.subscriptions[subscription.key] = (subscription, template)
                return agree()
            case _:
                return refuse(Failed(reason=FailureReason.UNRECOGNISED_VALUE,
                                     detail="subscribe with a search of a df-agent-description"))

    async def on_cancel(self, subscription: Subscription) -> None:
        self.subscriptions.pop(subscription.key, None)

    async def _notify(self, event: NotificationEvent, entry: DfAgentDescription) -> None:
        for key, (subscription, template) in list(self.subscriptions.items()):
            if not subscription.active:
                self.subscriptions.pop(key, None)
            elif matches(template, entry):
                await subscription.notify(DfNotification(event=event, description=entry))

    async def expire_leases(self) -> None:
        expired = self.pages.expired(time.monotonic())
        if expired:
            self.log.info("lease expired: %s", ", ".join(expired))
            await self._remove(expired)

    async def _remove(self, names) -> None:
        self.pages, removed = self.pages.without(names)
        for entry in removed:
            await self._notify(NotificationEvent.DEREGISTERED, entry)
