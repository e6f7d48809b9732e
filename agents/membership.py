"""How a MAgarRO agent joins the platform (paper, Figure 1, the Start service), over ACL only.

    membership = Membership(agent, ams="ams@host", service=ServiceDescription(type="render", ...),
                            lease=60.0)
    description = await membership.join()   # AMS register, AMS get-description, DF register
    await membership.renew()                 # DF modify (a new lease), AMS modify (heartbeat)

- AMS, fipa-request, fipa-agent-management: `register` an ams-agent-description (an agent
  restarted under the same name finds itself registered: it goes on), then `get-description`,
  whose `ap-description` names every platform service by type ("df", "blackboard",
  "repository", "master"; the launcher names the DF "fipa-df", which is read too).
- DF, fipa-request: `register` the df-agent-description with the service and a lease; `renew`
  sends `modify` (which renews the lease) and registers again when the DF lost the entry (its
  lease ran out, or the DF restarted). The AMS hears from the agent at each renewal too.

Failures are `MembershipError` with one line saying who answered what.
"""

from __future__ import annotations

import time

from magarro.ontology.agent_management import (
    AGENT_MANAGEMENT, AgentState, AmsAgentDescription, ApDescription, DfAgentDescription, Failed,
    FailureReason, GetDescription, Modify, Register, ServiceDescription,
)
from magarro.platform.interaction import Outcome

DF_TYPES = ("df", "fipa-df")
ANSWER_TIMEOUT = 10.0
REFRESH_AFTER = 2.0  # an ap-description younger than this is not asked for again


class MembershipError(RuntimeError):
    """The platform did not let the agent join (or keep its entry)."""


def _why(outcome: Outcome) -> str:
    content = outcome.content
    if isinstance(content, Failed):
        return f"{outcome.kind} ({content.reason.value}: {content.detail})"
    return f"{outcome.kind}" + (f" ({outcome.reason})" if outcome.reason else "")


def _failure_reason(outcome: Outcome) -> FailureReason | None:
    return outcome.content.reason if isinstance(outcome.content, Failed) else None


class Membership:
    """One agent's entries at the AMS and the DF (see module docstring)."""

    def __init__(self, agent, *, ams: str, service: ServiceDescription | None = None,
                 lease: float = 60.0, timeout: float = ANSWER_TIMEOUT) -> None:
        self.agent = agent
        self.ams = ams
        self.service = service
        self.lease = lease
        self.timeout = timeout
        self.description: ApDescription | None = None
        self.df: str | None = None
        self._described_at = float("-inf")

    async def _ask(self, to: str, action) -> Outcome:
        return await self.agent.request(to, action, ontology=AGENT_MANAGEMENT.name,
                                        timeout=self.timeout)

    async def join(self) -> ApDescription:
        me = AmsAgentDescription(name=self.agent.address, state=AgentState.ACTIVE)
        outcome = await self._ask(self.ams, Register(description=me))
        if not outcome.ok and _failure_reason(outcome) is not FailureReason.ALREADY_REGISTERED:
            raise MembershipError(f"AMS {self.ams} did not register {self.agent.address}: "
                                  f"{_why(outcome)}")
        description = await self.describe(force=True)
        if self.service is not None:
            self.df = next((a for t in DF_TYPES if (a := description.address_of(t))), None)
            if self.df is None:
                raise MembershipError(f"the platform description of {self.ams} names no DF "
                                      f"(service types {', '.join(DF_TYPES)})")
            await self._register_at_df()
        return description

    async def describe(self, *, force: bool = False) -> ApDescription:
        """The AMS's platform description (asked again when `force` and not asked just now)."""
        if self.description is not None and not (
                force and time.monotonic() - self._described_at > REFRESH_AFTER):
            return self.description
        outcome = await self._ask(self.ams, GetDescription())
        if not outcome.ok or not isinstance(outcome.content, ApDescription):
            raise MembershipError(f"AMS {self.ams} gave no platform description: "
                                  f"{_why(outcome)}")
        self.description, self._described_at = outcome.content, time.monotonic()
        return self.description

    async def address_of(self, service_type: str) -> str | None:
        """The address of a platform service; the description is asked again when it does not
        name the service yet (a service that started after this agent)."""
        description = await self.describe()
        address = description.address_of(service_type)
        if address is None:
            address = (await self.describe(force=True)).address_of(service_type)
        return address

    def _entry(self) -> DfAgentDescription:
        return DfAgentDescription(name=self.agent.address, services=(self.service,),
                                  lease_time=self.lease)

    async def _register_at_df(self) -> None:
        outcome = await self._ask(self.df, Register(description=self._entry()))
        if outcome.ok:
            return
        if _failure_reason(outcome) is FailureReason.ALREADY_REGISTERED:
            outcome = await self._ask(self.df, Modify(description=self._entry()))
            if outcome.ok:
                return
        raise MembershipError(f"DF {self.df} did not register {self.agent.address}: "
                              f"{_why(outcome)}")

    async def renew(self) -> None:
        """A new DF lease (registering again when the DF lost the entry), and a heartbeat to the
        AMS. MembershipError when the DF refuses."""
        if self.df is not None:
            outcome = await self._ask(self.df, Modify(description=self._entry()))
            if not outcome.ok:
                if _failure_reason(outcome) is FailureReason.NOT_REGISTERED:
                    await self._register_at_df()
                else:
                    raise MembershipError(f"DF {self.df} did not renew the lease of "
                                          f"{self.agent.address}: {_why(outcome)}")
        await self.heartbeat()

    async def heartbeat(self) -> bool:
        """Tells the AMS this agent is alive (a modify of its own entry); False when the AMS
        did not agree."""
        me = AmsAgentDescription(name=self.agent.address, state=AgentState.ACTIVE)
        return (await self._ask(self.ams, Modify(description=me))).ok
