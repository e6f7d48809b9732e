"""White and yellow pages as pure values: the AMS's and DF's policy, with no SPADE and no I/O.

- `matches(template, entry)`: FIPA template matching (SC00023 section 6.1): every field the
  template sets must be present in the entry; list fields (protocols, ontologies, languages) by
  inclusion; each service of the template must be matched by some service of the entry; empty
  or absent fields match anything.
- `search(entries, template, constraints)`: the matches, in registration order, at most
  `max-results` (None means all).
- `YellowPages` (the DF's table) and `WhitePages` (the AMS's) are immutable: each operation returns
  the new table and what happened, or raises `DirectoryRefusal` with a FIPA failure reason.
- Leases and liveness: `expired(...)` lists the entries whose lease has run out at `now`;
  `stale(...)` the agents not heard from within the liveness timeout.

Owners: only the agent named by an entry may modify or deregister it; the platform's own agents
(the AMS, telling the DF that an agent is gone) are trusted. The sender is the XMPP `from` of the
request, which both servers stamp with the authenticated account (magarro.platform.xmpp_server).
Who may ask at all (admission) is decided before these tables (magarro.platform.admission).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace

import msgspec

from magarro.ontology.agent_management import (
    AgentState, AmsAgentDescription, DfAgentDescription, FailureReason, SearchConstraints,
    ServiceDescription,
)

DEFAULT_LEASE_S = 60.0
# The longest lease the DF grants. An entry must end soon after its owner does, even when
# nothing tells the DF (pyjabber sends no presence for a killed client; an agent registered at
# the DF alone has no AMS liveness): a 24 h lease once outlived its owner by 15 minutes and
# kept a silent entry in every work. Owners renew at half their lease (membership).
MAX_LEASE_S = 120.0


class DirectoryRefusal(Exception):
    """A request the directory refuses, with the FIPA reason and a line for people."""

    def __init__(self, reason: FailureReason, detail: str) -> None:
        super().__init__(f"{reason.value}: {detail}")
        self.reason = reason
        self.detail = detail


def bare(jid: str) -> str:
    return jid.split("/", 1)[0]


def _includes(template: tuple[str, ...], values: tuple[str, ...]) -> bool:
    return set(template) <= set(values)


def service_matches(template: ServiceDescription, service: ServiceDescription) -> bool:
    for name in ("name", "type", "ownership"):
        wanted = getattr(template, name)
        if wanted and wanted != getattr(service, name):
            return False
    if not all(_includes(getattr(template, n), getattr(service, n))
               for n in ("protocols", "ontologies", "languages")):
        return False
    have = {(p.name, p.value) for p in service.properties}
    return all((p.name, p.value) in have for p in template.properties)


def matches(template: DfAgentDescription | AmsAgentDescription,
            entry: DfAgentDescription | AmsAgentDescription) -> bool:
    if type(template) is not type(entry):
        return False
    if template.name and bare(template.name) != bare(entry.name):
        return False
    if isinstance(template, AmsAgentDescription):
        return ((not template.ownership or template.ownership == entry.ownership)
                and (template.state is None or template.state == entry.state))
    if not all(_includes(getattr(template, n), getattr(entry, n))
               for n in ("protocols", "ontologies", "languages")):
        return False
    return all(any(service_matches(wanted, s) for s in entry.services)
               for wanted in template.services)


def search(entries: Iterable, template, constraints: SearchConstraints | None = None) -> tuple:
    limit = constraints.max_results if constraints is not None else None
    found = []
    for entry in entries:
        if limit is not None and len(found) >= limit:
            break
        if matches(template, entry):
            found.append(entry)
    return tuple(found)


def _authorise(sender: str, owner: str, trusted: frozenset[str]) -> None:
    if bare(sender) != bare(owner) and bare(sender) not in trusted:
        raise DirectoryRefusal(FailureReason.UNAUTHORISED,
                               f"{bare(sender)} may not change the entry of {bare(owner)}")


def _named(description, what: str) -> str:
    if not description.name:
        raise DirectoryRefusal(FailureReason.MISSING_PARAMETER, f"{what} without a name")
    return bare(description.name)


def granted_lease(asked: float | None, *, default: float = DEFAULT_LEASE_S,
                  maximum: float = MAX_LEASE_S) -> float:
    """The lease the DF grants: the one asked for, capped; the default when none is asked."""
    return default if asked is None else min(asked, maximum)


@dataclass(frozen=True, slots=True)
class YellowPages:
    """The DF's entries by agent (bare JID), each with its lease expiry (monotonic seconds)."""

    entries: Mapping[str, DfAgentDescription] = field(default_factory=dict)
    expiry: Mapping[str, float] = field(default_factory=dict)
    trusted: frozenset[str] = frozenset()
    default_lease: float = DEFAULT_LEASE_S
    max_lease: float = MAX_LEASE_S

    def _with(self, name: str, entry: DfAgentDescription | None, expires: float | None):
        entries, expiry = dict(self.entries), dict(self.expiry)
        if entry is None:
            entries.pop(name, None)
            expiry.pop(name, None)
        else:
            entries[name] = entry
            expiry[name] = expires
        return replace(self, entries=entries, expiry=expiry)

    def _stamped(self, description: DfAgentDescription, name: str, now: float,
                 wall_now: float) -> tuple[DfAgentDescription, float]:
        lease = granted_lease(description.lease_time, default=min(self.default_lease,
                                                                   self.max_lease),
                              maximum=self.max_lease)
        entry = msgspec.structs.replace(description, name=name, lease_time=lease,
                                        lease_expires=round(wall_now + lease, 3))
        return entry, now + lease

    def register(self, sender: str, description: DfAgentDescription, *, now: float,
                 wall_now: float) -> tuple[YellowPages, DfAgentDescription]:
        name = _named(description, "df-agent-description")
        _authorise(sender, name, self.trusted)
        if name in self.entries:
            raise DirectoryRefusal(FailureReason.ALREADY_REGISTERED, f"{name} is registered")
        entry, expires = self._stamped(description, name, now, wall_now)
        return self._with(name, entry, expires), entry

    def modify(self, sender: str, description: DfAgentDescription, *, now: float,
               wall_now: float) -> tuple[YellowPages, DfAgentDescription]:
        """Replaces the entry and renews its lease."""
        name = _named(description, "df-agent-description")
        _authorise(sender, name, self.trusted)
        if name not in self.entries:
            raise DirectoryRefusal(FailureReason.NOT_REGISTERED, f"{name} is not registered")
        entry, expires = self._stamped(description, name, now, wall_now)
        return self._with(name, entry, expires), entry

    def deregister(self, sender: str, description: DfAgentDescription
                   ) -> tuple[YellowPages, DfAgentDescription]:
        name = _named(description, "df-agent-description")
        _authorise(sender, name, self.trusted)
        if name not in self.entries:
            raise DirectoryRefusal(FailureReason.NOT_REGISTERED, f"{name} is not registered")
        return self._with(name, None, None), self.entries[name]

    def search(self, template: DfAgentDescription,
               constraints: SearchConstraints | None = None) -> tuple[DfAgentDescription, ...]:
        return search(self.entries.values(), template, constraints)

    def expired(self, now: float) -> tuple[str, ...]:
        return tuple(name for name, at in self.expiry.items() if at <= now)

    def without(self, names: Iterable[str]) -> tuple[YellowPages, tuple[DfAgentDescription, ...]]:
        """The table without these agents' entries, and the entries removed."""
        removed = tuple(self.entries[n] for n in names if n in self.entries)
        table = self
        for entry in removed:
            table = table._with(entry.name, None, None)
        return table, removed


@dataclass(frozen=True, slots=True)
class WhitePages:
    """The AMS's agents by bare JID, with the monotonic time each was last heard from."""

    agents: Mapping[str, AmsAgentDescription] = field(default_factory=dict)
    last_seen: Mapping[str, float] = field(default_factory=dict)
    trusted: frozenset[str] = frozenset()

    def _with(self, name: str, entry: AmsAgentDescription, seen: float | None):
        agents, last_seen = dict(self.agents), dict(self.last_seen)
        agents[name] = entry
        if seen is not None:
            last_seen[name] = seen
        return replace(self, agents=agents, last_seen=last_seen)

    def _live(self, name: str) -> bool:
        entry = self.agents.get(name)
        return entry is not None and entry.state != AgentState.GONE

    def register(self, sender: str, description: AmsAgentDescription, *, now: float
                 ) -> tuple[WhitePages, AmsAgentDescription]:
        name = _named(description, "ams-agent-description")
        _authorise(sender, name, self.trusted)
        if self._live(name):
            raise DirectoryRefusal(FailureReason.ALREADY_REGISTERED, f"{name} is registered")
        entry = msgspec.structs.replace(description, name=name,
                                        state=description.state or AgentState.ACTIVE)
        return self._with(name, entry, now), entry

    def modify(self, sender: str, description: AmsAgentDescription, *, now: float
               ) -> tuple[WhitePages, AmsAgentDescription]:
        """Changes ownership or state; also the heartbeat that keeps the agent alive."""
        name = _named(description, "ams-agent-description")
        _authorise(sender, name, self.trusted)
        if not self._live(name):
            raise DirectoryRefusal(FailureReason.NOT_REGISTERED, f"{name} is not registered")
        old = self.agents[name]
        entry = msgspec.structs.replace(old, ownership=description.ownership or old.ownership,
                                        state=description.state or old.state)
        return self._with(name, entry, now), entry

    def deregister(self, sender: str, description: AmsAgentDescription
                   ) -> tuple[WhitePages, AmsAgentDescription]:
        name = _named(description, "ams-agent-description")
        _authorise(sender, name, self.trusted)
        if name not in self.agents:
            raise DirectoryRefusal(FailureReason.NOT_REGISTERED, f"{name} is not registered")
        agents, last_seen = dict(self.agents), dict(self.last_seen)
        entry = agents.pop(name)
        last_seen.pop(name, None)
        return replace(self, agents=agents, last_seen=last_seen), entry

    def heard_from(self, sender: str, now: float) -> WhitePages:
        name = bare(sender)
        if not self._live(name):
            return self
        return replace(self, last_seen={**self.last_seen, name: now})

    def gone(self, names: Iterable[str]) -> tuple[WhitePages, tuple[str, ...]]:
        """Marks these agents gone (their process died); returns those that were live."""
        table, marked = self, []
        for name in names:
            if table._live(name):
                entry = msgspec.structs.replace(table.agents[name], state=AgentState.GONE)
                table = table._with(name, entry, None)
                marked.append(name)
        return table, tuple(marked)

    def stale(self, now: float, timeout: float) -> tuple[str, ...]:
        """Live agents not heard from for more than `timeout` seconds."""
        return tuple(name for name in self.agents
                     if self._live(name) and now - self.last_seen.get(name, now) > timeout)

    def search(self, template: AmsAgentDescription,
               constraints: SearchConstraints | None = None) -> tuple[AmsAgentDescription, ...]:
        return search(self.agents.values(), template, constraints)
