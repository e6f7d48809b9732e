"""The Agent Management System (white pages): an agent in its own right, reached only through ACL.

Protocols: fipa-request (responder), fipa-agent-management ontology: `register`, `deregister`,
`modify` (state or ownership; also the agent's heartbeat), `search` (with search-constraints)
of `ams-agent-description`s, and `get-description`, answered with the `ap-description` of the
platform: its name and every platform service with its address (DF, and later Blackboard,
Repository, Master). That is the paper's Start service: an agent given only the AMS's JID learns
every other address from it.

State: the `WhitePages` table (magarro.platform.directory, pure), with the life-cycle state of
each agent and when it was last heard from.

Liveness, two signals (docs/measured-facts.md#xmpp-servers): XMPP presence and the platform's
heartbeat.
- An agent that joins sends directed presence to the AMS (magarro.platform.membership); when its
  session ends the server sends the AMS `unavailable` (Prosody does within ~20 ms of a SIGKILL;
  pyjabber never does), and the AMS marks it gone at once.
- Every request from a registered agent counts as a heartbeat; an agent silent for longer than
  `heartbeat_timeout` is marked gone (this catches pyjabber's silence and a SIGSTOPped agent,
  which looks alive to both servers).
A gone agent's DF entries are removed: the AMS asks the DF to deregister it (fipa-request; the
DF trusts the AMS).

Admission (magarro.platform.admission): with a `join_token`, a `register` is refused
(`unauthorised`) unless the request carries the token in its `X-join-token` parameter; the
agents registered and alive, and the platform's own services (`trusted`), are admitted
(`admitted(jid)`, asked by the DF, Master, Blackboard and Repository of this process).
`get-description` and `search` stay open: the platform description names services, as DNS
would, and an agent must learn the AMS's services before it can be admitted.
"""

from __future__ import annotations

import time

from spade.behaviour import PeriodicBehaviour

from magarro.ontology.agent_management import (
    AGENT_MANAGEMENT, ONTOLOGY_NAME, AgentState, AmsAgentDescription, ApDescription, ApService,
    DfAgentDescription, Deregister, Done, Failed, FailureReason, GetDescription, Modify,
    Register, Result, Search,
)
from magarro.platform.admission import join_token_of, not_admitted
from magarro.platform.agent import FipaAgent
from magarro.platform.credentials import same_secret
from magarro.platform.df import answer_refusal, unsupported
from magarro.platform.directory import DirectoryRefusal, WhitePages, bare
from magarro.platform.interaction import Incoming, Reply, inform, refuse


class _LivenessSweeper(PeriodicBehaviour):
    async def run(self) -> None:
        await self.agent.sweep()


class AmsAgent(FipaAgent):
    """The platform's AMS. `df`: the DF's JID; `services`: the platform description."""

    def __init__(self, jid: str, password: str, *, port: int = 5222, df: str = "",
                 platform_name: str = "magarro", services: tuple[ApService, ...] = (),
                 heartbeat_timeout: float = 10.0, sweep_period: float = 0.25,
                 join_token: str | None = None, trusted=(), **kwargs) -> None:
        super().__init__(jid, password, port=port, **kwargs)
        self.df = df
        self.platform = ApDescription(name=platform_name, services=tuple(services))
        self.pages = WhitePages(trusted=frozenset({bare(jid)}))
        self.join_token = join_token
        self.trusted = frozenset({bare(jid), *(bare(t) for t in trusted),
                                  *(bare(a) for s in services for a in s.addresses if "@" in a)})
        self.heartbeat_timeout = heartbeat_timeout
        self.sweep_period = sweep_period

    async def setup(self) -> None:
        self.serve_requests(ONTOLOGY_NAME, self.on_request)
        self.add_behaviour(_LivenessSweeper(period=self.sweep_period))
        if self.client is not None:
            self.client.add_event_handler("presence_unavailable", self._on_unavailable)

    def admitted(self, jid: str) -> bool:
        """The platform's services, and agents registered here and not gone."""
        name = bare(jid)
        if name in self.trusted:
            return True
        entry = self.pages.agents.get(name)
        return entry is not None and entry.state is not AgentState.GONE

    def _may_join(self, incoming: Incoming) -> str | None:
        """Why this register is refused, or None."""
        if self.join_token is None or bare(incoming.sender) in self.trusted:
            return None
        presented = join_token_of(incoming.message.user_params)
        if same_secret(presented, self.join_token):
            return None
        return not_admitted(incoming.sender, "register") if presented is None else \
            f"{bare(incoming.sender)} presented a join token that is not this farm's"

    def add_service(self, service: ApService) -> None:
        """Adds (or replaces, by name) a platform service in the platform description; its
        addresses are trusted (admitted)."""
        kept = tuple(s for s in self.platform.services if s.name != service.name)
        self.platform = ApDescription(name=self.platform.name, services=(*kept, service))
        self.trusted |= {bare(a) for a in service.addresses if "@" in a}

    async def on_request(self, incoming: Incoming) -> Reply:
        sender, now = incoming.sender, time.monotonic()
        self.pages = self.pages.heard_from(sender, now)
        refusal = self._may_join(incoming) if isinstance(incoming.content, Register) else None
        try:
            match incoming.content:
                case GetDescription():
                    return inform(self.platform)
                case Register(description=AmsAgentDescription()) if refusal:
                    self.log.warning("refused %s: %s", incoming.sender, refusal)
                    return refuse(Failed(reason=FailureReason.UNAUTHORISED, detail=refusal))
                case Register(description=AmsAgentDescription() as d):
                    self.pages, entry = self.pages.register(sender, d, now=now)
                    return inform(Done(action="register", description=entry))
                case Modify(description=AmsAgentDescription() as d):
                    self.pages, entry = self.pages.modify(sender, d, now=now)
                    return inform(Done(action="modify", description=entry))
                case Deregister(description=AmsAgentDescription() as d):
                    self.pages, entry = self.pages.deregister(sender, d)
                    return inform(Done(action="deregister", description=entry))
                case Search(description=AmsAgentDescription() as template, constraints=c):
                    return inform(Result(items=self.pages.search(template, c)))
                case Register() | Modify() | Deregister() | Search():
                    return refuse(Failed(reason=FailureReason.UNRECOGNISED_VALUE,
                                         detail="the AMS holds ams-agent-descriptions; "
                                                f"services are registered with the DF ({self.df})"))
                case _:
                    return unsupported(f"the AMS does not serve {type(incoming.content).__name__}"
                                       " requests")
        except DirectoryRefusal as refusal:
            return answer_refusal(refusal)

    def _on_unavailable(self, presence) -> None:
        name = str(presence["from"].bare)
        if name in self.pages.agents:
            self.log.info("presence unavailable: %s", name)
            self.submit(self.mark_gone([name]))

    async def sweep(self) -> None:
        stale = self.pages.stale(time.monotonic(), self.heartbeat_timeout)
        if stale:
            self.log.info("silent for more than %gs: %s", self.heartbeat_timeout, stale)
            await self.mark_gone(stale)

    async def mark_gone(self, names) -> None:
        self.pages, marked = self.pages.gone(names)
        for name in marked:
            self.log.info("agent gone: %s", name)
            if self.df:
                outcome = await self.request(
                    self.df, Deregister(description=DfAgentDescription(name=name)),
                    ontology=AGENT_MANAGEMENT.name, timeout=5.0)
                if not outcome.ok and outcome.kind != "failed":
                    self.log.warning("the DF did not deregister %s: %s", name, outcome.kind)
