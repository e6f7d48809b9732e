"""The AMS's and DF's policy as pure functions: matching, search constraints, leases, owners."""

from __future__ import annotations

import pytest

from magarro.ontology.agent_management import (
    AGENT_MANAGEMENT, AgentState, AmsAgentDescription, DfAgentDescription, FailureReason,
    Property, Register, SearchConstraints, ServiceDescription,
)
from magarro.ontology.language import ContentError
from magarro.platform.directory import DirectoryRefusal, WhitePages, YellowPages, matches

RENDER = ServiceDescription(type="render", name="mitsuba", protocols=("fipa-contract-net",),
                            properties=(Property(name="variant", value="llvm_ad_rgb"),))


def _df(name, *services, lease=None):
    return DfAgentDescription(name=name, services=services, lease_time=lease)


def _register(pages, name, *services, lease=None, now=0.0):
    pages, _ = pages.register(name, _df(name, *services, lease=lease), now=now, wall_now=1000 + now)
    return pages


def test_matches__empty_template__matches_any_entry():
    assert matches(DfAgentDescription(), _df("a@x", RENDER))


def test_matches__service_type_and_protocol_subset__matches():
    template = DfAgentDescription(services=(ServiceDescription(
        type="render", protocols=("fipa-contract-net",)),))
    assert matches(template, _df("a@x", RENDER))


def test_matches__other_service_type_or_property_value__does_not_match():
    assert not matches(DfAgentDescription(services=(ServiceDescription(type="store"),)),
                       _df("a@x", RENDER))
    other = ServiceDescription(properties=(Property(name="variant", value="cuda"),))
    assert not matches(DfAgentDescription(services=(other,)), _df("a@x", RENDER))


def test_matches__name_given_as_full_jid__compares_bare_jids():
    assert matches(DfAgentDescription(name="a@x/res"), _df("a@x", RENDER))


def test_df_search__max_results_two_of_five__first_two_in_registration_order():
    pages = YellowPages()
    for i in range(5):
        pages = _register(pages, f"r{i}@x", RENDER)
    found = pages.search(DfAgentDescription(services=(ServiceDescription(type="render"),)),
                         SearchConstraints(max_results=2))
    assert [e.name for e in found] == ["r0@x", "r1@x"]


def test_df_register__twice__already_registered():
    pages = _register(YellowPages(), "a@x", RENDER)
    with pytest.raises(DirectoryRefusal) as refusal:
        _register(pages, "a@x", RENDER)
    assert refusal.value.reason is FailureReason.ALREADY_REGISTERED


def test_df_deregister__unknown_agent__not_registered():
    with pytest.raises(DirectoryRefusal) as refusal:
        YellowPages().deregister("a@x", _df("a@x"))
    assert refusal.value.reason is FailureReason.NOT_REGISTERED


def test_df_modify__by_another_agent__unauthorised_and_by_trusted_ams__allowed():
    pages = _register(YellowPages(trusted=frozenset({"ams@x"})), "a@x", RENDER)
    with pytest.raises(DirectoryRefusal) as refusal:
        pages.deregister("b@x/r", _df("a@x"))
    assert refusal.value.reason is FailureReason.UNAUTHORISED
    pages, removed = pages.deregister("ams@x/r", _df("a@x"))
    assert removed.name == "a@x" and not pages.entries


def test_df_register__without_name__missing_parameter():
    with pytest.raises(DirectoryRefusal) as refusal:
        YellowPages().register("a@x", _df(""), now=0, wall_now=0)
    assert refusal.value.reason is FailureReason.MISSING_PARAMETER


def test_df_lease__expires_unless_renewed_by_modify():
    # a@x and b@x both lease 2 s at t=0; b renews at t=1.5; at t=2.5 only a has expired
    pages = _register(_register(YellowPages(), "a@x", RENDER, lease=2), "b@x", RENDER, lease=2)
    pages, entry = pages.modify("b@x", _df("b@x", RENDER, lease=2), now=1.5, wall_now=1001.5)
    assert entry.lease_expires == 1003.5
    assert pages.expired(1.9) == ()
    assert pages.expired(2.5) == ("a@x",)
    pages, removed = pages.without(pages.expired(2.5))
    assert [e.name for e in removed] == ["a@x"] and list(pages.entries) == ["b@x"]


def test_df_lease__none_asked__default_granted():
    pages = _register(YellowPages(default_lease=30), "a@x", RENDER)
    assert pages.entries["a@x"].lease_time == 30


def test_ams__register_heartbeat_then_silence__stale_then_gone_then_may_register_again():
    pages, entry = WhitePages().register("a@x/r", AmsAgentDescription(name="a@x"), now=0)
    assert entry.state is AgentState.ACTIVE
    pages = pages.heard_from("a@x/r", now=4)
    assert pages.stale(now=5, timeout=2) == ()
    assert pages.stale(now=7, timeout=2) == ("a@x",)
    pages, marked = pages.gone(["a@x"])
    assert marked == ("a@x",) and pages.agents["a@x"].state is AgentState.GONE
    assert pages.stale(now=100, timeout=2) == ()
    pages, _ = pages.register("a@x", AmsAgentDescription(name="a@x"), now=101)
    assert pages.agents["a@x"].state is AgentState.ACTIVE


def test_ams_search__by_state__finds_only_that_state():
    pages, _ = WhitePages().register("a@x", AmsAgentDescription(name="a@x"), now=0)
    pages, _ = pages.register("b@x", AmsAgentDescription(name="b@x"), now=0)
    pages, _ = pages.gone(["b@x"])
    found = pages.search(AmsAgentDescription(state=AgentState.GONE))
    assert [e.name for e in found] == ["b@x"]


@pytest.mark.parametrize("content, problem", [
    ('{"@type":"register"}', "description"),
    ('{"@type":"register","description":{"@type":"df-agent-description","lease-time":-1}}',
     "lease-time"),
    ('{"@type":"search","description":{"@type":"df-agent-description"},'
     '"constraints":{"@type":"search-constraints","max-results":"all"}}', "max-results"),
    ('{"@type":"enrol"}', "enrol"),
])
def test_ontology_decode__malformed_content__content_error_names_the_problem(content, problem):
    with pytest.raises(ContentError, match=problem):
        AGENT_MANAGEMENT.decode(content)


def test_ontology__register_round_trip__same_value():
    value = Register(description=_df("a@x", RENDER, lease=5))
    assert AGENT_MANAGEMENT.decode(AGENT_MANAGEMENT.encode(value)) == value
