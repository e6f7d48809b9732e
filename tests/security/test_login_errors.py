"""Issue 11, item 20: a login that fails for want of TLS says so, not "wrong password"; an
agent given the server's certificate verifies the server, and says so when it does not match.

A Prosody configured without a certificate offers SCRAM-SHA-1 only, over a stream without TLS,
and SPADE's client (slixmpp) uses no mechanism there; SPADE reports every login failure as one
`AuthenticationFailure`, and the launcher used to call it a wrong password.
"""

from __future__ import annotations

import pytest

from magarro.platform.agent import FipaAgent
from magarro.platform.launcher import PlatformError, start_agent
from magarro.platform.xmpp_server import ProsodyServer

pytestmark = pytest.mark.slow


class ProsodyWithoutTls(ProsodyServer):
    """The generated configuration without the tls module, the certificate and the demand for
    encryption (as an operator's hand-made configuration might be)."""

    def _command(self) -> list[str]:
        command = super()._command()
        config = self.run_dir / "prosody.cfg.lua"
        text = config.read_text().replace('"tls", ', "").replace(
            "c2s_require_encryption = true", "c2s_require_encryption = false")
        config.write_text("\n".join(line for line in text.splitlines() if "ssl =" not in line))
        return command


@pytest.fixture
def plain_prosody(tmp_path):
    if not ProsodyServer.available():
        pytest.skip("prosody is not installed")
    server = ProsodyWithoutTls(tmp_path)
    try:
        yield server.start()
    finally:
        server.stop()


@pytest.mark.prosody
async def test_start_agent__server_without_tls__no_appropriate_login_method(plain_prosody):
    agent = FipaAgent(plain_prosody.jid("lonely"), "a-good-password", port=plain_prosody.port)
    with pytest.raises(PlatformError) as refused:
        await start_agent(agent, plain_prosody, timeout=10)
    text = str(refused.value)
    assert "no appropriate login method" in text and "SCRAM-SHA-1" in text
    assert "enable TLS" in text and "wrong password" not in text


@pytest.fixture
def impostor_certificate(tmp_path):
    """A self-signed certificate for `localhost` that is not the session server's."""
    from magarro.platform.xmpp_server import self_signed_certificate

    return self_signed_certificate(tmp_path, "localhost")[1]


async def test_start_agent__server_not_the_one_the_certificate_names__tls_error(
        xmpp, impostor_certificate):
    # the agent trusts only the impostor's certificate: the real server fails verification
    import dataclasses

    endpoint = dataclasses.replace(xmpp, certificate=impostor_certificate)
    agent = FipaAgent(xmpp.unique_jid("careful"), "a-good-password", port=xmpp.port)
    with pytest.raises(PlatformError, match=r"is not the one .* certifies: .*certificate verify"):
        await start_agent(agent, endpoint, timeout=10)


async def test_start_agent__the_servers_own_certificate__verified_and_connected(xmpp):
    agent = FipaAgent(xmpp.unique_jid("careful"), "a-good-password", port=xmpp.port)
    await start_agent(agent, xmpp, timeout=10)
    try:
        assert agent.verify_security and agent.is_alive()
    finally:
        await agent.stop()
