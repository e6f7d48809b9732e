"""The platform's content language: JSON objects tagged with their type, decoded into typed terms.

An ontology is a named, closed set of term types. Each term type is a frozen, keyword-only
`msgspec.Struct` deriving from `Term`; on the wire a term is one JSON object whose `"@type"` field
names it in kebab-case (`DfAgentDescription` -> `"df-agent-description"`) and whose other fields
are the struct's fields, also in kebab-case (`max_results` -> `"max-results"`). The tag field is
`"@type"`, not `"type"`, because FIPA terms have fields named `type` (service-description):

    class SearchConstraints(Term):          # tag "search-constraints"
        max_results: int | None = None      # field "max-results"

    PING = register_ontology(Ontology("ping", SearchConstraints, ...))
    text = PING.encode(SearchConstraints(max_results=3))
    # '{"@type":"search-constraints","max-results":3}'
    value = ontology_named("ping").decode(text)   # SearchConstraints(max_results=3)

A term may set its own tag (`class Foo(Term, tag="render-task")`). Decoding is strict: bad JSON,
a missing or unknown `"@type"`, a field of the wrong type, a missing required field and an
unknown field all raise `ContentError`, whose message names the problem and where
(`ontology ping: Expected `int`, got `str` - at `$.max-results``). Handlers then `match` on the
decoded type and answer not-understood with that message.

API (stable): `Term`, `Ontology(name, *types)` with `.name`, `.types`, `.tags`, `.encode(value)
-> str`, `.decode(content: str | bytes) -> Term`, `value in ontology`; `register_ontology(o) -> o`,
`ontology_named(name) -> Ontology` (ContentError for an unknown name), `registered_ontologies()`,
`decode_content(ontology_name, content)`, `ContentError`, `kebab(name)`.

This module is generic: it knows no ontology's vocabulary. Each ontology lives in its own module
(`magarro.ontology.agent_management`, ...) and registers itself when imported.
"""

from __future__ import annotations

import re
from typing import Any, Union

import msgspec

__all__ = [
    "ContentError",
    "Ontology",
    "Term",
    "decode_content",
    "kebab",
    "ontology_named",
    "register_ontology",
    "registered_ontologies",
]


class ContentError(ValueError):
    """Content that is not a term of the named ontology (or an ontology that is not known)."""


_CAMEL_BOUNDARY = re.compile(r"(?<=[a-z0-9])(?=[A-Z])|(?<=[A-Z])(?=[A-Z][a-z])")


def kebab(name: str) -> str:
    """`DfAgentDescription` -> `df-agent-description`, `AMSAgentDescription` ->
    `ams-agent-description`."""
    return _CAMEL_BOUNDARY.sub("-", name).lower()


class Term(
    msgspec.Struct,
    frozen=True,
    kw_only=True,
    tag_field="@type",
    tag=kebab,
    rename="kebab",
    forbid_unknown_fields=True,
):
    """Base of every ontology term: frozen, keyword-only, tagged by its kebab-case type name."""


class _NeverSent(Term, tag="\x00never"):
    """Keeps every ontology's decoder a tagged union, so a single-type ontology still requires
    its `"@type"` field. It cannot be produced by valid JSON text from a well-behaved sender
    (its tag is a control character) and is refused if it is."""


def _tag_of(struct_type: type) -> str:
    info = msgspec.inspect.type_info(struct_type)
    tag = getattr(info, "tag", None)
    if not isinstance(tag, str):
        raise TypeError(f"{struct_type.__name__} has no string tag; derive it from Term")
    return tag


class Ontology:
    """A named set of term types with one validating JSON decoder."""

    __slots__ = ("name", "types", "tags", "_decoder", "_encoder")

    def __init__(self, name: str, *types: type) -> None:
        if not name or not isinstance(name, str):
            raise ValueError("an ontology needs a non-empty name")
        if not types:
            raise ValueError(f"ontology {name!r} has no term types")
        for struct_type in types:
            if not (isinstance(struct_type, type) and issubclass(struct_type, msgspec.Struct)):
                raise TypeError(f"ontology {name!r}: {struct_type!r} is not a msgspec Struct")
            config = struct_type.__struct_config__
            if not config.frozen:
                raise TypeError(f"ontology {name!r}: {struct_type.__name__} must be frozen")
            if config.tag_field != "@type":
                raise TypeError(f"ontology {name!r}: {struct_type.__name__} must be tagged by "
                                "the '@type' field (derive it from Term)")
        tags = [_tag_of(t) for t in types]
        duplicates = sorted({t for t in tags if tags.count(t) > 1})
        if duplicates:
            raise ValueError(f"ontology {name!r}: duplicate tags {duplicates}")
        self.name = name
        self.types: tuple[type, ...] = tuple(types)
        self.tags: dict[str, type] = dict(zip(tags, types))
        self._decoder = msgspec.json.Decoder(Union[(*types, _NeverSent)])  # noqa: UP007
        self._encoder = msgspec.json.Encoder()

    def __contains__(self, value: object) -> bool:
        return type(value) in self.types

    def __repr__(self) -> str:
        return f"Ontology({self.name!r}, {', '.join(self.tags)})"

    def encode(self, value: Any) -> str:
        """The JSON text of one term of this ontology."""
        if type(value) not in self.types:
            raise ContentError(f"ontology {self.name}: {type(value).__name__} is not one of its "
                               f"terms ({', '.join(self.tags)})")
        return self._encoder.encode(value).decode("utf-8")

    def decode(self, content: str | bytes) -> Any:
        """The term that `content` encodes; ContentError naming the problem otherwise."""
        if isinstance(content, str):
            content = content.encode("utf-8", "surrogatepass")
        if not content.strip():
            raise ContentError(f"ontology {self.name}: empty content, expected a JSON object "
                               f"with a \"@type\" field ({', '.join(self.tags)})")
        try:
            value = self._decoder.decode(content)
        except msgspec.ValidationError as error:  # a subclass of DecodeError: first
            raise ContentError(f"ontology {self.name}: {self._explain(error)}") from None
        except msgspec.DecodeError as error:
            raise ContentError(f"ontology {self.name}: not valid JSON: {error}") from None
        if isinstance(value, _NeverSent):
            raise ContentError(f"ontology {self.name}: unknown type")
        return value

    def _explain(self, error: msgspec.ValidationError) -> str:
        text = str(error)
        if text.endswith("at `$.@type`") and text.startswith("Invalid value"):
            return f"unknown type {text.split(' - ')[0][len('Invalid value '):]}, expected one " \
                   f"of {', '.join(self.tags)}"
        if text.startswith("Object missing required field `@type`"):
            return f"missing the \"@type\" field, expected one of {', '.join(self.tags)}"
        return text


_REGISTRY: dict[str, Ontology] = {}


def register_ontology(ontology: Ontology) -> Ontology:
    """Makes `ontology` known by its name; registering another one under a taken name fails."""
    known = _REGISTRY.get(ontology.name)
    if known is not None and known is not ontology:
        raise ValueError(f"an ontology named {ontology.name!r} is already registered")
    _REGISTRY[ontology.name] = ontology
    return ontology


def ontology_named(name: str) -> Ontology:
    try:
        return _REGISTRY[name]
    except KeyError:
        known = ", ".join(sorted(_REGISTRY)) or "none"
        raise ContentError(f"unknown ontology {name!r} (known: {known})") from None


def registered_ontologies() -> tuple[str, ...]:
    return tuple(sorted(_REGISTRY))


def decode_content(ontology_name: str, content: str | bytes) -> Any:
    """Decodes `content` with the registered ontology `ontology_name`."""
    return ontology_named(ontology_name).decode(content)
