"""Which render agents may be offered a work's tasks, as pure functions (no SPADE, no I/O).

A render agent advertises its `capabilities` (variant, cores, memory, tags) as properties of its
`render` service at the DF, one property per value so that the DF's own template matching (a
template's properties must all be present, FIPA SC00023 6.1) can select agents by tag:

    variant=llvm_ad_rgb  cores=8  memory-gib=31.2  tag=gpu  tag=big-mem

A work's `requirement` is met by an agent that has every tag it names and, when it names a
variant, runs it: `llvm` (a backend) matches any `llvm_*` variant, `llvm_ad_rgb` only itself.
An agent that advertises nothing (or something unreadable) meets only the empty requirement.

`offered` is the Master's filter before a cfp or an announcement: the agents that meet the
requirement, less those cut off from this work (3 failed tasks of it) and those the farm isolates
(`magarro.agents.failure_record`). When nobody is left, `waiting_for` says why in one line for
people, most specific first: "no agent with tag gpu", "no agent with variant cuda", "no agent
with tags gpu and big-mem together", "render-1 failed 3 tasks of this work", "render-2 isolated
until 14:05:00 UTC".
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Mapping

import msgspec

from magarro.ontology.agent_management import DfAgentDescription, Property, ServiceDescription
from magarro.ontology.rendering import RENDERING, Capabilities, Requirement

VARIANT, CORES, MEMORY, TAG = "variant", "cores", "memory-gib", "tag"


def properties_of(capabilities: Capabilities) -> tuple[Property, ...]:
    """The DF service properties that advertise `capabilities` (one `tag` property per tag)."""
    return (Property(name=VARIANT, value=capabilities.variant),
            Property(name=CORES, value=str(capabilities.cores)),
            Property(name=MEMORY, value=f"{capabilities.memory_gib:.1f}"),
            *(Property(name=TAG, value=tag) for tag in capabilities.tags))


def capabilities_of(service: ServiceDescription) -> Capabilities | None:
    """What a DF service description advertises; None when it says nothing readable (an agent
    that does not advertise, or values out of the ontology's ranges)."""
    values: dict[str, str] = {}
    tags: list[str] = []
    for prop in service.properties:
        if prop.name == TAG:
            tags.append(prop.value)
        else:
            values.setdefault(prop.name, prop.value)
    try:
        cores, memory = int(values[CORES]), float(values[MEMORY])
        if not math.isfinite(memory):
            return None
        capabilities = Capabilities(variant=values[VARIANT], cores=cores, memory_gib=memory,
                                    tags=tuple(dict.fromkeys(tags)))
        RENDERING.decode(RENDERING.encode(capabilities))  # the ontology's ranges and patterns
    except (KeyError, ValueError, msgspec.ValidationError):
        return None
    return capabilities


def advertised(entries: Iterable[DfAgentDescription],
               service_type: str = "render") -> dict[str, Capabilities | None]:
    """DF search results -> each agent's advertised capabilities (None: nothing readable)."""
    found: dict[str, Capabilities | None] = {}
    for entry in entries:
        service = next((s for s in entry.services if s.type == service_type), None)
        if entry.name and service is not None:
            found[entry.name] = capabilities_of(service)
    return found


def template_properties(requirement: Requirement | None) -> tuple[Property, ...]:
    """DF template properties that select agents with the requirement's tags (the variant, a
    prefix match, is left to `meets`)."""
    return tuple(Property(name=TAG, value=t) for t in (requirement.tags if requirement else ()))


def is_empty(requirement: Requirement | None) -> bool:
    return requirement is None or (not requirement.tags and requirement.variant is None)


def runs_variant(wanted: str, variant: str) -> bool:
    return variant == wanted or ("_" not in wanted and variant.startswith(wanted + "_"))


def meets(requirement: Requirement | None, capabilities: Capabilities | None) -> bool:
    if is_empty(requirement):
        return True
    if capabilities is None:
        return False
    if not set(requirement.tags) <= set(capabilities.tags):
        return False
    return requirement.variant is None or runs_variant(requirement.variant, capabilities.variant)


def offered(agents: Mapping[str, Capabilities | None], requirement: Requirement | None, *,
            cut_off: Iterable[str] = (), isolated: Mapping[str, float] | None = None) -> list[str]:
    """The agents (by name) that may get this work's cfps and announcements, sorted."""
    excluded = set(cut_off) | set(isolated or {})
    return sorted(a for a, c in agents.items() if a not in excluded and meets(requirement, c))


def waiting_for(agents: Mapping[str, Capabilities | None], requirement: Requirement | None, *,
                cut_off: Iterable[str] = (), isolated: Mapping[str, float] | None = None) -> str:
    """Why `offered` is empty, in one line; "" when it is not."""
    if offered(agents, requirement, cut_off=cut_off, isolated=isolated):
        return ""
    if not agents:
        return "no render agent at the DF"
    matching = [a for a, c in agents.items() if meets(requirement, c)]
    if not matching:
        return _unmet(agents, requirement)
    cut_off, isolated = set(cut_off), dict(isolated or {})
    reasons = []
    for agent in sorted(matching):
        if agent in isolated:
            until = time.strftime("%H:%M:%S UTC", time.gmtime(isolated[agent]))
            reasons.append(f"{_short(agent)} isolated until {until}")
        elif agent in cut_off:
            reasons.append(f"{_short(agent)} failed 3 tasks of this work")
    return "; ".join(reasons)


def _unmet(agents: Mapping[str, Capabilities | None], requirement: Requirement) -> str:
    known = [c for c in agents.values() if c is not None]
    have = {t for c in known for t in c.tags}
    absent = [t for t in requirement.tags if t not in have]
    if absent:
        return f"no agent with tag{'s' if len(absent) > 1 else ''} {' and '.join(absent)}"
    wanted = requirement.variant
    if wanted is not None and not any(runs_variant(wanted, c.variant) for c in known):
        return f"no agent with variant {wanted}"
    if len(requirement.tags) > 1 and not any(set(requirement.tags) <= set(c.tags) for c in known):
        return f"no agent with tags {' and '.join(requirement.tags)} together"
    parts = [f"tag{'s' if len(requirement.tags) > 1 else ''} {' and '.join(requirement.tags)}"
             if requirement.tags else "", f"variant {wanted}" if wanted else ""]
    return "no agent with " + " and ".join(p for p in parts if p)


def _short(agent: str) -> str:
    return agent.split("@", 1)[0]
