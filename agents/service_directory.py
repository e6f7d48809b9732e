"""Where the platform's services are, for an agent that uses them: one lookup for every agent.

The AMS's platform description (`ap-description`, the paper's Start service) names the
platform's services: the DF, the Master, the Blackboard, the Model Repository. The render
agents and the user's client both find them here:

- `address_of(kind)`: the service's JID from the description last heard; a kind it does not
  name (a service that started after this agent joined) asks the AMS again, at most every
  `refresh_after` seconds, so a missing service costs one message per period, not one per use;
- `forget(kind)`: a service that did not answer is looked up again at its next use;
- `repository()`: the Repository's blob server (`repository-info`) and the upload credential
  it gives this agent (ACL parameter `X-upload-credential`), asked once and kept until
  `forget("repository")`.

Every failure is a `ServiceUnavailable` naming the service and why.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from magarro.agents.upload_credentials import upload_credential_of
from magarro.ontology.agent_management import ApDescription, GetDescription
from magarro.ontology.rendering import ONTOLOGY_NAME as RENDERING, RepositoryInfo, RepositoryQuery
from magarro.platform.membership import MembershipError, ask

REFRESH_AFTER_S = 2.0   # a description younger than this is not asked again
TIMEOUT_S = 10.0


class ServiceUnavailable(Exception):
    """A service the platform does not name, or that did not answer as it should."""


@dataclass(frozen=True)
class RepositoryAccess:
    """The Model Repository's blob server as it told this agent."""

    address: str             # the Repository agent's JID
    base_url: str
    credential: str | None   # this agent's upload credential (None: uploads need none)


class ServiceDirectory:
    """`ServiceDirectory(agent, ams, platform=None)`: `agent` is the `FipaAgent` that asks."""

    def __init__(self, agent, ams: str, platform: ApDescription | None = None, *,
                 refresh_after: float = REFRESH_AFTER_S, timeout: float = TIMEOUT_S) -> None:
        self.agent = agent
        self.ams = ams
        self.platform = platform
        self.refresh_after = refresh_after
        self.timeout = timeout
        self._described_at = time.monotonic() if platform is not None else float("-inf")
        self._stale: set[str] = set()
        self._repository: RepositoryAccess | None = None

    async def describe(self) -> ApDescription:
        """Asks the AMS for the platform description now (ServiceUnavailable)."""
        self._described_at = time.monotonic()
        try:
            description = await ask(self.agent, self.ams, GetDescription(),
                                    timeout=self.timeout)
        except MembershipError as error:
            raise ServiceUnavailable(f"no MAgarRO platform answers at {self.ams}: "
                                     f"{error}") from None
        if not isinstance(description, ApDescription):
            raise ServiceUnavailable(f"{self.ams} answered {type(description).__name__}, not "
                                     "a platform description")
        self.platform = description
        self._stale.clear()
        return description

    async def address_of(self, kind: str) -> str | None:
        """The JID of the platform's `kind` service, or None when the platform names none."""
        address = self.platform.address_of(kind) if self.platform is not None else None
        if (address is None or kind in self._stale) \
                and time.monotonic() - self._described_at >= self.refresh_after:
            try:
                address = (await self.describe()).address_of(kind)
            except ServiceUnavailable:
                pass            # the AMS is silent: the address heard last, if any
        return address

    async def require(self, kind: str) -> str:
        """`address_of(kind)`, or ServiceUnavailable saying the platform names none."""
        address = await self.address_of(kind)
        if address is None:
            raise ServiceUnavailable(f"the platform at {self.ams} names no {kind}")
        return address

    def forget(self, kind: str) -> None:
        """`kind` did not answer: its next use asks the AMS again (when `refresh_after`
        allows; until then the address heard last is used)."""
        self._stale.add(kind)
        if kind == "repository":
            self._repository = None

    async def repository(self) -> RepositoryAccess:
        """The Repository's blob server and this agent's upload credential (asked once)."""
        if self._repository is not None:
            return self._repository
        address = await self.require("repository")
        outcome = await self.agent.query(address, RepositoryQuery(), ontology=RENDERING,
                                         timeout=self.timeout)
        if not outcome.ok or not isinstance(outcome.content, RepositoryInfo):
            raise ServiceUnavailable(f"the Model Repository {address} did not say where its "
                                     f"blobs are: {outcome.kind} {outcome.reason}".strip())
        self._repository = RepositoryAccess(address=address, base_url=outcome.content.base_url,
                                            credential=upload_credential_of(outcome.message))
        return self._repository
