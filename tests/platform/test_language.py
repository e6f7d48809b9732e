"""The JSON content language: typed, tagged, strictly decoded terms."""

import msgspec
import pytest

from magarro.ontology.errors import ERROR, Error
from magarro.ontology.language import (
    ContentError, Ontology, Term, decode_content, kebab, ontology_named, register_ontology,
)


class ServiceDescription(Term):
    name: str
    type: str = ""  # FIPA service-descriptions have a "type" field: the tag is "@type"


class SearchConstraints(Term):
    max_results: int | None = None


class RenderTask(Term, tag="render-task"):
    tile: tuple[int, int, int, int]
    spp: int = 16


class Nested(Term):
    constraints: SearchConstraints
    services: tuple[str, ...] = ()


def _fields_ok():
    try:
        return Ontology("test-lang", ServiceDescription, SearchConstraints, RenderTask, Nested)
    except Exception as e:  # pragma: no cover
        pytest.fail(str(e))


TEST = register_ontology(_fields_ok())


def test_kebab__camel_and_acronyms():
    assert kebab("DfAgentDescription") == "df-agent-description"
    assert kebab("AMSAgentDescription") == "ams-agent-description"
    assert kebab("Error") == "error"


def test_encode__tag_and_kebab_fields():
    assert TEST.encode(SearchConstraints(max_results=3)) == \
        '{"@type":"search-constraints","max-results":3}'


@pytest.mark.parametrize("value", [
    SearchConstraints(), SearchConstraints(max_results=0),
    RenderTask(tile=(0, 0, 8, 8)), ServiceDescription(name="r", type="render"), Nested(constraints=SearchConstraints(max_results=1),
                                          services=("a", "b")),
])
def test_round_trip__value_equal(value):
    assert TEST.decode(TEST.encode(value)) == value


def test_decode__bytes_accepted():
    assert TEST.decode(b'{"@type":"search-constraints"}') == SearchConstraints()


@pytest.mark.parametrize("content, words", [
    ("{", "not valid JSON"),
    ("", "empty content"),
    ('{"@type":"nope"}', "unknown type 'nope'"),
    ('{"max-results":1}', 'missing the "@type" field'),
    ('{"@type":"search-constraints","max-results":"x"}', "Expected `int | null`, got `str`"),
    ('{"@type":"render-task"}', "missing required field `tile`"),
    ('{"@type":"render-task","tile":[0,0,8,8],"bogus":1}', "unknown field `bogus`"),
    ('[1, 2]', "Expected `object`, got `array`"),
    ('{"@type":"\\u0000never"}', "unknown type"),
])
def test_decode__bad_content__content_error_names_problem(content, words):
    with pytest.raises(ContentError) as caught:
        TEST.decode(content)
    assert words in str(caught.value)
    assert "test-lang" in str(caught.value)


def test_decode__wrong_field_type_names_path():
    with pytest.raises(ContentError, match=r"\$\.constraints\.max-results"):
        TEST.decode('{"@type":"nested","constraints":{"@type":"search-constraints",'
                    '"max-results":"x"}}')


def test_single_type_ontology__still_requires_tag():
    with pytest.raises(ContentError, match='missing the "@type"'):
        ERROR.decode('{"reason":"x"}')
    assert ERROR.decode('{"@type":"error","reason":"x"}') == Error(reason="x")


def test_encode__foreign_value__content_error():
    with pytest.raises(ContentError, match="not one of its terms"):
        TEST.encode(Error(reason="x"))


def test_registry__unknown_name__content_error_lists_known():
    with pytest.raises(ContentError, match="unknown ontology 'nope'.*test-lang"):
        ontology_named("nope")
    assert decode_content("test-lang", '{"@type":"search-constraints"}') == SearchConstraints()


def test_registry__second_ontology_same_name__refused():
    with pytest.raises(ValueError, match="already registered"):
        register_ontology(Ontology("test-lang", SearchConstraints))
    assert register_ontology(TEST) is TEST


def test_ontology__rejects_mutable_and_untagged_structs():
    class Mutable(msgspec.Struct, tag_field="type", tag=True):
        a: int = 0

    class Untagged(msgspec.Struct, frozen=True):
        a: int = 0

    with pytest.raises(TypeError, match="frozen"):
        Ontology("x", Mutable)
    with pytest.raises(TypeError, match="tagged"):
        Ontology("x", Untagged)
    with pytest.raises(ValueError, match="duplicate tags"):
        Ontology("x", SearchConstraints, SearchConstraints)


def test_decode__structs_are_frozen():
    value = TEST.decode('{"@type":"search-constraints","max-results":2}')
    with pytest.raises(AttributeError):
        value.max_results = 3
