"""The `magarro-error` ontology: why the platform did not understand, or gave up on, a message.

The platform's own not-understood replies (content that does not decode, an unknown ontology,
an out-of-sequence performative, a message no behaviour expects) carry one `Error` term:

    {"@type": "error", "reason": "ontology ping: Expected `int`, got `str` - at `$.max-results`"}

with `ontology` = `magarro-error`, so any client decodes them without knowing the ontology of
the message it sent.
"""

from __future__ import annotations

from magarro.ontology.language import Ontology, Term, register_ontology


class Error(Term):
    """A reason in plain words, meant for logs and for people."""

    reason: str


ERROR = register_ontology(Ontology("magarro-error", Error))
ERROR_ONTOLOGY = ERROR.name


def error_content(reason: str) -> str:
    """The JSON text of one `Error` term."""
    return ERROR.encode(Error(reason=reason))
