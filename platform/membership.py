"""How an agent joins the platform knowing only the AMS's JID (the paper's Start service).

    membership = await join(agent, ams_jid, services=(ServiceDescription(type="render"),))
    membership.platform.address_of("fipa-df")   # learnt from the AMS's get-description
    ...
    await membership.leave()

`join` asks the AMS for the platform description, registers the agent with the AMS, sends the
AMS directed presence (so that the server tells the AMS when the agent's session ends), registers
the agent's services with the DF under a lease, and starts a heartbeat that renews both: a
`modify` to the AMS every `heartbeat` seconds and a `modify` to the DF at half the lease.
An agent whose process dies stops renewing, and the platform drops it within seconds; an agent
that was dropped while alive (paused past the timeout) registers again at its next heartbeat.

`token`: the farm's join token, sent with every `register` to the AMS in the ACL parameter
`X-join-token` (magarro.platform.admission); without it the AMS of a farm refuses `unauthorised`
and the DF then refuses the agent's services.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass

from spade.behaviour import PeriodicBehaviour

from magarro.ontology.agent_management import (
    AGENT_MANAGEMENT, AgentState, AmsAgentDescription, ApDescription, DfAgentDescription,
    Deregister, Done, FailureReason, GetDescription, Modify, Register, Result, Search, SearchConstraints,
    ServiceDescription,
)
from magarro.platform.admission import JOIN_TOKEN_PARAM
from magarro.platform.agent import FipaAgent

ONTOLOGY = AGENT_MANAGEMENT.name


class MembershipError(RuntimeError):
    """The AMS or DF did not do what was asked; the message says who answered what."""


def _explain(what: str, outcome) -> str:
    detail = getattr(outcome.content, "detail", "") or getattr(outcome.content, "reason", "")
    reason = getattr(outcome.content, "reason", "")
    return f"{what}: {outcome.kind}" + (f" ({reason}: {detail})" if detail else "")


def _not_registered(outcome) -> bool:
    return outcome.kind == "failed" and \
        getattr(outcome.content, "reason", None) is FailureReason.NOT_REGISTERED


def token_params(token: str | None) -> tuple[tuple[str, str], ...]:
    return ((JOIN_TOKEN_PARAM, token),) if token else ()


async def ask(agent: FipaAgent, to: str, action, *, timeout: float = 5.0, user_params=()):
    """One fipa-request with the agent-management ontology; the inform's content or an error."""
    outcome = await agent.request(to, action, ontology=ONTOLOGY, timeout=timeout,
                                  user_params=user_params)
    if not outcome.ok:
        raise MembershipError(_explain(f"{type(action).__name__.lower()} at {to}", outcome))
    return outcome.content


async def search_df(agent: FipaAgent, df: str, template: DfAgentDescription,
                    max_results: int | None = None, timeout: float = 5.0
                    ) -> tuple[DfAgentDescription, ...]:
    result = await ask(agent, df, Search(description=template,
                                         constraints=SearchConstraints(max_results=max_results)),
                       timeout=timeout)
    if not isinstance(result, Result):
        raise MembershipError(f"search at {df}: answered {type(result).__name__}, not result")
    return result.items


class _Heartbeat(PeriodicBehaviour):
    def __init__(self, membership: Membership, period: float) -> None:
        super().__init__(period=period)
        self.membership = membership

    async def run(self) -> None:
        try:
            await self.membership.renew()
        except MembershipError as error:
            self.agent.log.warning("heartbeat: %s", error)


@dataclass
class Membership:
    agent: FipaAgent
    ams: str
    platform: ApDescription
    df: str
    entry: DfAgentDescription | None
    lease: float
    heartbeat: float
    token: str | None = None
    _beats: int = 0
    _behaviour: _Heartbeat | None = None

    async def renew(self) -> None:
        """One heartbeat. An agent the platform dropped meanwhile (marked gone after a pause,
        lease run out) registers again instead of failing for ever."""
        me = AmsAgentDescription(name=self.agent.address, state=AgentState.ACTIVE)
        outcome = await self.agent.request(self.ams, Modify(description=me), ontology=ONTOLOGY)
        if _not_registered(outcome):
            self.agent.log.warning("the AMS had dropped %s: registering again", me.name)
            await ask(self.agent, self.ams, Register(description=AmsAgentDescription(
                name=self.agent.address)), user_params=token_params(self.token))
        elif not outcome.ok:
            raise MembershipError(_explain(f"modify at {self.ams}", outcome))
        self._beats += 1
        if self.entry is not None and self._beats * self.heartbeat >= self.lease / 2:
            self._beats = 0
            outcome = await self.agent.request(self.df, Modify(description=self.entry),
                                               ontology=ONTOLOGY)
            if _not_registered(outcome):
                self.agent.log.warning("the DF had dropped %s: registering again", me.name)
                done = await ask(self.agent, self.df, Register(description=self.entry))
                self.entry = done.description if isinstance(done, Done) else self.entry
            elif not outcome.ok:
                raise MembershipError(_explain(f"modify at {self.df}", outcome))

    async def leave(self) -> None:
        if self._behaviour is not None:
            self._behaviour.kill()
            self._behaviour = None
        if self.entry is not None:
            await ask(self.agent, self.df, Deregister(description=self.entry))
            self.entry = None
        await ask(self.agent, self.ams, Deregister(description=AmsAgentDescription(
            name=self.agent.address)))


async def join(agent: FipaAgent, ams: str, *, services: tuple[ServiceDescription, ...] = (),
               lease: float = 30.0, heartbeat: float = 2.0, timeout: float = 5.0,
               token: str | None = None) -> Membership:
    platform = await ask(agent, ams, GetDescription(), timeout=timeout)
    if not isinstance(platform, ApDescription):
        raise MembershipError(f"get-description at {ams}: answered {type(platform).__name__}")
    df = platform.address_of("fipa-df")
    if df is None:
        raise MembershipError(f"the platform description from {ams} names no DF")
    await ask(agent, ams, Register(description=AmsAgentDescription(name=agent.address)),
              timeout=timeout, user_params=token_params(token))
    if agent.client is not None:
        agent.client.send_presence(pto=ams)  # the server will tell the AMS when we are gone
    entry = None
    if services:
        done = await ask(agent, df, Register(description=DfAgentDescription(
            name=agent.address, services=tuple(services), lease_time=lease)), timeout=timeout)
        entry = done.description if isinstance(done, Done) else None
        if agent.client is not None:
            agent.client.send_presence(pto=df)  # the DF ends the entry with our session
        if entry is not None and entry.lease_time:
            lease = min(lease, entry.lease_time)  # renew within what the DF granted
    membership = Membership(agent=agent, ams=ams, platform=platform, df=df, entry=entry,
                            lease=lease, heartbeat=heartbeat, token=token)
    membership._behaviour = _Heartbeat(membership, heartbeat)
    agent.add_behaviour(membership._behaviour)
    await asyncio.sleep(0)
    return membership
