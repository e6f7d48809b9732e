"""Where a farm listens and the name it hands out: `--bind ADDRESS` and `--advertise HOST`.

Agents on another machine need three things to name one reachable host: the XMPP server they
dial, the JID domain of every account, and the Repository URL in the AMS's platform description.
SPADE dials an agent's JID domain as the TCP host, and pyjabber drops messages whose domain is not
its own (docs/measured-facts.md#xmpp-servers), so the domain cannot differ from what agents dial.
One rule for all of them, pure and tested without a network:

    bind 127.0.0.1 (the default)  -> host "localhost" (this machine only, as before)
    bind 10.0.0.5                 -> host "10.0.0.5"
    bind 0.0.0.0                  -> --advertise is required (which of the machine's addresses?)
    --advertise farm.lan          -> host "farm.lan", whatever the bind

The host is the JID domain (`ams@10.0.0.5`), the name the embedded server's certificate carries
(an IP SAN for an address, a DNS SAN for a name), and the host of every blob URL. A name given to
`--advertise` must resolve to the bound address on every machine of the farm.
"""

from __future__ import annotations

import ipaddress
from dataclasses import dataclass

LOOPBACK = "127.0.0.1"
LOOPBACK_DOMAIN = "localhost"
WILDCARD = "0.0.0.0"


class AddressError(ValueError):
    """A --bind/--advertise pair that cannot give agents a reachable host; one line."""


@dataclass(frozen=True, kw_only=True, slots=True)
class BindAddress:
    """`bind`: the local address servers listen on; `host`: what every agent dials and names."""

    bind: str = LOOPBACK
    host: str = LOOPBACK_DOMAIN

    @property
    def dial(self) -> str:
        """The address a process on this machine connects to, to reach the bound servers."""
        return LOOPBACK if self.bind == WILDCARD else self.bind

    @property
    def url_host(self) -> str:
        """The host in the URLs handed out: the advertised host, or on a loopback-only farm
        the bound address itself (`localhost` may resolve to ::1 first, where nothing listens)."""
        return self.bind if self.host == LOOPBACK_DOMAIN else self.host


def is_ip_address(host: str) -> bool:
    try:
        ipaddress.ip_address(host)
        return True
    except ValueError:
        return False


def resolve_bind(bind: str | None = None, advertise: str | None = None) -> BindAddress:
    """The listening address and the advertised host for `--bind` and `--advertise`."""
    bind = (bind or LOOPBACK).strip()
    advertise = (advertise or "").strip() or None
    if bind not in (WILDCARD, LOOPBACK_DOMAIN):
        try:
            version = ipaddress.ip_address(bind).version
        except ValueError:
            raise AddressError(f"--bind {bind!r}: expected an IPv4 address of this machine, "
                               "e.g. 10.0.0.5, or 0.0.0.0 with --advertise") from None
        if version != 4:
            raise AddressError(f"--bind {bind}: only IPv4 addresses are supported")
    if bind == LOOPBACK_DOMAIN:
        bind = LOOPBACK
    if advertise is not None:
        if any(c in advertise for c in "/@: ") or advertise.startswith("["):
            raise AddressError(f"--advertise {advertise!r}: expected a host name or IPv4 "
                               "address (it becomes the JID domain), no port or scheme")
        return BindAddress(bind=bind, host=advertise.lower())
    if bind == WILDCARD:
        raise AddressError(f"--bind {bind} listens on every address: give "
                           "--advertise HOST, the name or address agents on other machines "
                           "dial (it is also the JID domain and the name on the certificate)")
    # 127.0.0.1 keeps the name every earlier farm used; another address names itself
    return BindAddress(bind=bind, host=LOOPBACK_DOMAIN if bind == LOOPBACK else bind)
