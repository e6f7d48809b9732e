"""The servers the platform owns: free or checked ports, readiness, stop by process group."""

from __future__ import annotations

import os
import socket
import time

import pytest

from magarro.platform.xmpp_server import (
    EmbeddedServer, PortInUse, ProsodyServer, ServerError, accepts_connections,
    check_port_free, wait_until_answering,
)


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
        return True
    except ProcessLookupError:
        return False


def test_check_port_free__port_taken__clear_error_names_the_port():
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen()
        port = sock.getsockname()[1]
        with pytest.raises(PortInUse, match=f"port {port} .* in use"):
            check_port_free(port)


def test_embedded_server__asked_port_taken__refuses_before_starting(tmp_path):
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen()
        server = EmbeddedServer(tmp_path, port=sock.getsockname()[1])
        with pytest.raises(PortInUse):
            server.start()
        assert server.process is None


def test_wait_until_answering__nothing_listening__server_does_not_answer():
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    with pytest.raises(ServerError, match="does not answer"):
        wait_until_answering("127.0.0.1", port, timeout=0.3)


@pytest.mark.slow
@pytest.mark.parametrize("kind", [EmbeddedServer,
                                  pytest.param(ProsodyServer, marks=pytest.mark.prosody)])
def test_server__started_then_stopped__port_answers_then_whole_group_gone(tmp_path, kind):
    if kind is ProsodyServer and not ProsodyServer.available():
        pytest.skip("prosody is not installed")
    server = kind(tmp_path)
    endpoint = server.start()
    pgid = server.process.pid
    assert accepts_connections("127.0.0.1", endpoint.port)
    started = time.monotonic()
    server.stop()
    assert time.monotonic() - started < 5
    assert not _group_alive(pgid)
    assert not accepts_connections("127.0.0.1", endpoint.port)
