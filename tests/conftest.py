"""Fixtures shared by every test folder: one embedded (pyjabber) and one Prosody server per session.

Each yields an `XmppEndpoint` (domain, port, `unique_jid(prefix)`, `password_for(jid)`); agents
register in-band, so any fresh JID works. Both servers listen on loopback, on free ports, in
their own process groups, with their files under pytest's temporary folder.
"""

from __future__ import annotations

import pytest

from magarro.platform.xmpp_server import EmbeddedServer, ProsodyServer


@pytest.fixture(scope="session")
def embedded_xmpp(tmp_path_factory):
    server = EmbeddedServer(tmp_path_factory.mktemp("pyjabber"))
    endpoint = server.start()
    try:
        yield endpoint
    finally:
        server.stop()


@pytest.fixture(scope="session")
def prosody_xmpp(tmp_path_factory):
    if not ProsodyServer.available():
        pytest.skip("prosody is not installed (make test installs Debian's prosody package)")
    server = ProsodyServer(tmp_path_factory.mktemp("prosody"))
    endpoint = server.start()
    try:
        yield endpoint
    finally:
        server.stop()


@pytest.fixture(scope="session",
                params=["embedded", pytest.param("prosody", marks=pytest.mark.prosody)])
def xmpp(request):
    """Either server, so that a test runs on both (the prosody run is marked `prosody`)."""
    return request.getfixturevalue(f"{request.param}_xmpp")
