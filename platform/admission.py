"""Admission: which agents the platform acts for (pure, no SPADE; docs/security.md).

An XMPP account is only an address: the servers let anyone register one (in-band registration),
and the server stamps each stanza's `from` with the account that sent it. Being *admitted* is
what lets an agent use the platform: the AMS admits an agent whose `register` request carries the
farm's join token in the ACL user parameter `X-join-token` (a message parameter, so it never
appears in the trace, which records contents), and an admitted agent stays admitted while it is
registered and alive at the AMS. The platform's own services (AMS, DF, Master, Blackboard,
Repository, Analyst) are admitted by configuration.

The DF, the Master, the Blackboard and the Repository ask an `AdmissionCheck` (the AMS, in the
same process) before they act, and refuse anyone else with FIPA's `unauthorised`.
"""

from __future__ import annotations

from typing import Protocol

JOIN_TOKEN_PARAM = "X-join-token"
TOKEN_ENV = "MAGARRO_JOIN_TOKEN"


class AdmissionCheck(Protocol):
    def admitted(self, jid: str) -> bool:
        """Whether the platform acts for `jid` (bare or full JID) now."""


def bare(jid: str) -> str:
    return jid.split("/", 1)[0]


def join_token_of(user_params: tuple[tuple[str, str], ...]) -> str | None:
    """The join token among a message's user parameters (names compare case-insensitively)."""
    for name, value in user_params:
        if name.lower() == JOIN_TOKEN_PARAM.lower():
            return value
    return None


def not_admitted(jid: str, action: str) -> str:
    """The refusal detail, the same words at every service."""
    return (f"{bare(jid)} is not admitted to this platform, so it may not {action}: register "
            f"with the AMS presenting the farm's join token ({JOIN_TOKEN_PARAM})")


class Everyone:
    """The check of a platform with no join token (tests of one service alone)."""

    def admitted(self, jid: str) -> bool:
        return True
