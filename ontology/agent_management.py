"""The fipa-agent-management ontology (FIPA SC00023), as typed, tagged msgspec structs.

Contents are JSON objects (magarro.ontology.language) whose `"@type"` field is the kebab-case FIPA name (`register`,
`df-agent-description`, ...). The full schema, with examples, is docs/ontology-fipa-agent-management.md.

Actions (content of a `request`): `register`, `deregister`, `modify`, `search`, `get-description`.
Answers: `inform` with `done` (the action succeeded), `result` (search hits), `ap-description`
(get-description); `refuse` or `failure` with a `failure-reason`.
DF subscriptions (fipa-subscribe): the `subscribe` content is a `search`, each notification an
`inform` with a `df-notification`.

Lease times are durations in seconds (FIPA writes an absolute date); the DF answers with the
`lease-expires` Unix time it granted.
"""

from __future__ import annotations

from enum import StrEnum
from typing import Annotated

from msgspec import Meta

from magarro.ontology.language import Ontology, Term, register_ontology

ONTOLOGY_NAME = "fipa-agent-management"

# A lease of a few milliseconds up to about four months; a result count that is not negative.
Seconds = Annotated[float, Meta(gt=0, le=1e7)]
Count = Annotated[int, Meta(ge=0, le=1_000_000)]


class _Value(Term, omit_defaults=True):
    """Terms of this ontology leave out fields at their default value on the wire."""


class AgentState(StrEnum):
    """FIPA agent life-cycle states (SC00023 section 5)."""

    INITIATED = "initiated"
    ACTIVE = "active"
    SUSPENDED = "suspended"
    WAITING = "waiting"
    TRANSIT = "transit"
    GONE = "gone"  # the platform's own: the agent's process died or stopped answering


class FailureReason(StrEnum):
    ALREADY_REGISTERED = "already-registered"
    NOT_REGISTERED = "not-registered"
    UNAUTHORISED = "unauthorised"
    MISSING_PARAMETER = "missing-parameter"
    UNRECOGNISED_VALUE = "unrecognised-value"
    UNSUPPORTED_FUNCTION = "unsupported-function"
    INTERNAL_ERROR = "internal-error"


class Property(_Value, tag="property"):
    name: str
    value: str


class ServiceDescription(_Value, tag="service-description"):
    """A service an agent offers. As a search template, empty fields match anything."""

    name: str = ""
    type: str = ""
    protocols: tuple[str, ...] = ()
    ontologies: tuple[str, ...] = ()
    languages: tuple[str, ...] = ()
    ownership: str = ""
    properties: tuple[Property, ...] = ()


class DfAgentDescription(_Value, tag="df-agent-description"):
    """A DF entry. `name` is the agent's bare JID; `lease-time` the seconds asked for."""

    name: str = ""
    services: tuple[ServiceDescription, ...] = ()
    protocols: tuple[str, ...] = ()
    ontologies: tuple[str, ...] = ()
    languages: tuple[str, ...] = ()
    lease_time: Seconds | None = None
    lease_expires: float | None = None  # set by the DF in answers: Unix time


class AmsAgentDescription(_Value, tag="ams-agent-description"):
    name: str = ""
    ownership: str = ""
    state: AgentState | None = None


class SearchConstraints(_Value, tag="search-constraints"):
    max_results: Count | None = None
    max_depth: Count | None = None  # accepted; the DF is not federated, so depth 1 always


class ApService(_Value, tag="ap-service"):
    """One platform service (DF, Blackboard, Repository, Master...) and its addresses (JIDs/URLs)."""

    name: str
    type: str
    addresses: tuple[str, ...] = ()


class ApDescription(_Value, tag="ap-description"):
    """The agent platform: its name and services (the paper's Start service, Figure 1)."""

    name: str
    services: tuple[ApService, ...] = ()

    def address_of(self, service_type: str) -> str | None:
        for service in self.services:
            if service.type == service_type and service.addresses:
                return service.addresses[0]
        return None


Description = DfAgentDescription | AmsAgentDescription


class Register(_Value, tag="register"):
    description: Description


class Deregister(_Value, tag="deregister"):
    description: Description


class Modify(_Value, tag="modify"):
    description: Description


class Search(_Value, tag="search"):
    description: DfAgentDescription | AmsAgentDescription
    constraints: SearchConstraints = SearchConstraints()


class GetDescription(_Value, tag="get-description"):
    pass


Action = Register | Deregister | Modify | Search | GetDescription


class Done(_Value, tag="done"):
    """The action succeeded; `description` is the entry as the service now holds it."""

    action: str
    description: DfAgentDescription | AmsAgentDescription | None = None


class Result(_Value, tag="result"):
    items: tuple[DfAgentDescription | AmsAgentDescription, ...] = ()


class Failed(_Value, tag="failure-reason"):
    reason: FailureReason
    detail: str = ""


class NotificationEvent(StrEnum):
    REGISTERED = "registered"
    MODIFIED = "modified"
    DEREGISTERED = "deregistered"  # by the agent, by lease expiry or because it is gone


class DfNotification(_Value, tag="df-notification"):
    event: NotificationEvent
    description: DfAgentDescription


Content = (Register | Deregister | Modify | Search | GetDescription | Done | Result | Failed
           | ApDescription | DfNotification)


AGENT_MANAGEMENT = register_ontology(Ontology(
    ONTOLOGY_NAME, Register, Deregister, Modify, Search, GetDescription, Done, Result, Failed,
    ApDescription, DfNotification, DfAgentDescription, AmsAgentDescription, ServiceDescription,
    SearchConstraints, ApService, Property))
