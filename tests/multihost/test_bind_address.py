"""`--bind` and `--advertise`: which address servers listen on, and which host every agent dials,
names in its JID and finds on the certificate and in blob URLs (magarro.platform.bind_address)."""

from __future__ import annotations

import socket
import subprocess
import sys

import pytest

from magarro.platform.bind_address import AddressError, BindAddress, resolve_bind
from magarro.platform.xmpp_server import (
    EmbeddedServer, ProsodyServer, accepts_connections, prosody_config, self_signed_certificate,
)


@pytest.mark.parametrize("bind, advertise, expected", [
    (None, None, BindAddress(bind="127.0.0.1", host="localhost")),      # as every earlier farm
    ("localhost", None, BindAddress(bind="127.0.0.1", host="localhost")),
    ("10.0.0.5", None, BindAddress(bind="10.0.0.5", host="10.0.0.5")),  # the address names itself
    ("0.0.0.0", "Farm.LAN", BindAddress(bind="0.0.0.0", host="farm.lan")),
    ("10.0.0.5", "farm.lan", BindAddress(bind="10.0.0.5", host="farm.lan")),
    ("127.0.0.1", "10.0.0.5", BindAddress(bind="127.0.0.1", host="10.0.0.5")),  # e.g. a tunnel
])
def test_resolve_bind__bind_and_advertise__listening_address_and_host(bind, advertise, expected):
    assert resolve_bind(bind, advertise) == expected


@pytest.mark.parametrize("bind, advertise, message", [
    ("0.0.0.0", None, "give --advertise HOST"),       # which of the machine's addresses?
    ("farm.lan", None, "expected an IPv4 address"),   # a name may resolve to several
    ("::1", None, "only IPv4"),
    ("10.0.0.5", "farm.lan:5222", "no port or scheme"),
    ("10.0.0.5", "http://farm.lan", "no port or scheme"),
])
def test_resolve_bind__unusable_pair__one_line_error(bind, advertise, message):
    with pytest.raises(AddressError, match=message):
        resolve_bind(bind, advertise)


def test_bind_address__urls_name_the_host__loopback_farm_keeps_its_address():
    assert resolve_bind("10.0.0.5").url_host == "10.0.0.5"
    assert resolve_bind("0.0.0.0", "farm.lan").url_host == "farm.lan"
    assert resolve_bind("0.0.0.0", "farm.lan").dial == "127.0.0.1"
    assert resolve_bind().url_host == "127.0.0.1"  # localhost may resolve to ::1 first


@pytest.mark.parametrize("host", ["10.0.0.5", "farm.lan"])
def test_self_signed_certificate__verifies_for_the_host_it_names(tmp_path, host):
    # an address gets an IP name, a host name a DNS name: what TLS clients match
    _, cert = self_signed_certificate(tmp_path, host)
    shown = subprocess.run(["openssl", "x509", "-in", str(cert), "-noout", "-ext",
                            "subjectAltName"], capture_output=True, text=True, check=True).stdout
    assert shown.split("\n")[1].strip() == \
        (f"IP Address:{host}" if host[0].isdigit() else f"DNS:{host}")


def test_prosody_config__bound_address__listens_there_only(tmp_path):
    text = prosody_config(domain="10.0.0.5", port=5222, data_path=tmp_path, key=tmp_path / "k",
                          cert=tmp_path / "c", log_path=tmp_path / "log", bind="10.0.0.5")
    assert 'interfaces = { "10.0.0.5" }' in text and "127.0.0.1" not in text
    assert 'VirtualHost "10.0.0.5"' in text


@pytest.mark.slow
@pytest.mark.parametrize("kind", [EmbeddedServer,
                                  pytest.param(ProsodyServer, marks=pytest.mark.prosody)])
def test_server__bound_to_one_address__answers_there_and_nowhere_else(tmp_path, kind):
    # 127.0.0.2 is this machine's too (all of 127/8 is loopback): a server told to bind it must
    # not answer on 127.0.0.1, which its domain `localhost` names (pyjabber on its own binds its
    # domain's address and the LAN address)
    if kind is ProsodyServer and not ProsodyServer.available():
        pytest.skip("prosody is not installed")
    with kind(tmp_path, domain="localhost", bind="127.0.0.2") as endpoint:
        assert accepts_connections("127.0.0.2", endpoint.port)
        assert not accepts_connections("127.0.0.1", endpoint.port)


@pytest.mark.slow
@pytest.mark.parametrize("command", ["serve", "up"])
def test_command__bind_all_addresses_without_advertise__refused_in_one_line(tmp_path, command):
    run = subprocess.run([sys.executable, "-m", "magarro.agents.cli", command, "--bind",
                          "0.0.0.0"], cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert run.returncode == 2
    assert run.stderr.strip().count("\n") == 0 and "--advertise HOST" in run.stderr, run.stderr
    assert not list(tmp_path.glob("runs/*/pyjabber.log"))  # refused before any server started


def test_render_blob_failure__repository_unreachable__one_line_naming_bind_and_advertise():
    # what `magarro render --xmpp` says when the farm's Repository URL does not answer here
    from magarro.agents.blob_store import BlobError, BlobFault
    from magarro.agents.commands.render_farm import blob_failure

    unreachable = blob_failure("cannot store the scene", BlobError(
        BlobFault.UNAVAILABLE, "http://127.0.0.1:4242/blobs/ab: Cannot connect"))
    assert "127.0.0.1:4242" in unreachable and "--bind ADDRESS or --advertise HOST" in unreachable
    assert "\n" not in unreachable
    mismatch = blob_failure("cannot fetch the result", BlobError(BlobFault.DIGEST_MISMATCH, "x"))
    assert "--advertise" not in mismatch


@pytest.mark.slow
def test_serve__repository_port_taken__refused_in_one_line_before_anything_starts(tmp_path):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        run = subprocess.run([sys.executable, "-m", "magarro.agents.cli", "serve",
                              "--repository-port", str(port)], cwd=tmp_path, capture_output=True,
                             text=True, timeout=60)
    assert run.returncode == 2
    assert f"port {port} on 127.0.0.1 is in use" in run.stderr and \
        "--repository-port" in run.stderr and run.stderr.strip().count("\n") == 0, run.stderr
    assert not list(tmp_path.glob("runs/*/pyjabber.log"))
