"""The eligibility policy: capabilities in DF properties, requirements, the offered agents and
the waiting line (pure, no SPADE)."""

from __future__ import annotations

import pytest

from magarro.agents.eligibility import (
    advertised, capabilities_of, meets, offered, properties_of, template_properties, waiting_for,
)
from magarro.ontology.agent_management import DfAgentDescription, Property, ServiceDescription
from magarro.ontology.rendering import RENDERING, Capabilities, Requirement
from magarro.ontology.language import ContentError
from magarro.platform.directory import service_matches


def caps(*tags, variant="llvm_ad_rgb", cores=4, memory=15.5):
    return Capabilities(variant=variant, cores=cores, memory_gib=memory, tags=tags)


def service(capabilities):
    return ServiceDescription(type="render", properties=properties_of(capabilities))


def test_capabilities__through_df_properties__read_back_equal():
    # caps -> properties (one per tag) -> caps
    original = caps("gpu", "big-mem", variant="cuda_ad_rgb", cores=16, memory=251.7)
    props = properties_of(original)
    assert [p.value for p in props if p.name == "tag"] == ["gpu", "big-mem"]
    assert capabilities_of(service(original)) == original


@pytest.mark.parametrize("props", [
    (),                                                               # an agent that says nothing
    (Property(name="variant", value="llvm_ad_rgb"), Property(name="cores", value="4")),
    (Property(name="variant", value="llvm_ad_rgb"), Property(name="cores", value="four"),
     Property(name="memory-gib", value="8")),
    (Property(name="variant", value="vulkan"), Property(name="cores", value="4"),
     Property(name="memory-gib", value="8")),
    (Property(name="variant", value="llvm_ad_rgb"), Property(name="cores", value="4"),
     Property(name="memory-gib", value="nan")),
    (Property(name="variant", value="llvm_ad_rgb"), Property(name="cores", value="4"),
     Property(name="memory-gib", value="8"), Property(name="tag", value="GPU!")),
])
def test_capabilities__missing_or_unreadable_properties__none(props):
    assert capabilities_of(ServiceDescription(type="render", properties=props)) is None


def test_df_template__required_tags__match_only_agents_with_all_of_them():
    # the DF's own template matching selects by tag: the subscription's template
    template = ServiceDescription(type="render",
                                  properties=template_properties(Requirement(tags=("gpu",))))
    assert service_matches(template, service(caps("big-mem", "gpu")))
    assert not service_matches(template, service(caps("big-mem")))


@pytest.mark.parametrize("requirement, capabilities, expected", [
    (None, None, True),                                           # no requirement: anyone
    (Requirement(), caps(), True),
    (Requirement(tags=("gpu",)), None, False),                    # advertises nothing
    (Requirement(tags=("gpu",)), caps("gpu", "big-mem"), True),
    (Requirement(tags=("gpu", "big-mem")), caps("gpu"), False),   # every tag
    (Requirement(variant="llvm"), caps(), True),                  # a backend: any llvm_*
    (Requirement(variant="llvm"), caps(variant="llvmx_rgb"), False),
    (Requirement(variant="cuda"), caps(), False),
    (Requirement(variant="llvm_ad_rgb"), caps(), True),           # a full name: only itself
    (Requirement(variant="llvm_ad_spectral"), caps(), False),
    (Requirement(tags=("gpu",), variant="cuda"), caps("gpu", variant="cuda_ad_rgb"), True),
])
def test_meets__requirement_against_capabilities(requirement, capabilities, expected):
    assert meets(requirement, capabilities) is expected


def test_offered__cut_off_and_isolated_agents_left_out_sorted():
    agents = {"c@h": caps("gpu"), "a@h": caps("gpu"), "b@h": caps("gpu"), "d@h": caps()}
    got = offered(agents, Requirement(tags=("gpu",)), cut_off={"b@h"}, isolated={"c@h": 9e9})
    assert got == ["a@h"]


@pytest.mark.parametrize("agents, requirement, expected", [
    ({}, None, "no render agent at the DF"),
    ({"a@h": caps()}, Requirement(tags=("gpu",)), "no agent with tag gpu"),
    ({"a@h": None}, Requirement(tags=("gpu",)), "no agent with tag gpu"),
    ({"a@h": caps("gpu")}, Requirement(tags=("gpu", "big-mem", "fast")),
     "no agent with tags big-mem and fast"),
    ({"a@h": caps()}, Requirement(variant="cuda"), "no agent with variant cuda"),
    ({"a@h": caps("gpu"), "b@h": caps("big-mem")}, Requirement(tags=("gpu", "big-mem")),
     "no agent with tags gpu and big-mem together"),
    ({"a@h": caps("gpu"), "b@h": caps(variant="cuda_ad_rgb")},
     Requirement(tags=("gpu",), variant="cuda"), "no agent with tag gpu and variant cuda"),
    ({"a@h": caps("gpu")}, Requirement(tags=("gpu",)), ""),        # someone may: no waiting
])
def test_waiting_for__nobody_meets_the_requirement__says_what_is_missing(agents, requirement,
                                                                         expected):
    assert waiting_for(agents, requirement) == expected


def test_waiting_for__matching_agents_excluded__names_them_and_why():
    agents = {"render-1@h": caps("gpu"), "render-2@h": caps("gpu"), "render-3@h": caps()}
    line = waiting_for(agents, Requirement(tags=("gpu",)), cut_off={"render-1@h"},
                       isolated={"render-2@h": 0.0})
    assert line == "render-1 failed 3 tasks of this work; render-2 isolated until 00:00:00 UTC"


def test_advertised__df_results__by_name_only_render_services():
    entries = (DfAgentDescription(name="a@h", services=(service(caps("gpu")),)),
               DfAgentDescription(name="b@h", services=(ServiceDescription(type="render"),)),
               DfAgentDescription(name="c@h", services=(ServiceDescription(type="other"),)))
    assert advertised(entries) == {"a@h": caps("gpu"), "b@h": None}


def test_work_request__requirement__round_trips_and_bad_tag_refused():
    text = ('{"@type":"work-request","work-id":"w1","scene":{"@type":"blob-ref","url":'
            '"http://h/b","sha256":"' + "0" * 64 + '","size":1},"requires":{"@type":'
            '"requirement","tags":["gpu"],"variant":"llvm"}}')
    work = RENDERING.decode(text)
    assert work.requires == Requirement(tags=("gpu",), variant="llvm")
    with pytest.raises(ContentError, match="tags"):
        RENDERING.decode(text.replace('"gpu"', '"GPU card"'))
    with pytest.raises(ContentError, match="variant"):
        RENDERING.decode(text.replace('"llvm"}', '"vulkan"}'))
