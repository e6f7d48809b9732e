"""XMPP servers the platform starts and stops itself: pyjabber (SPADE's embedded server) and Prosody.

Why not `spade.run(..., embedded_xmpp_server=True)` (docs/measured-facts.md#xmpp-servers): it
hard-codes localhost and ports 5222/5269/9090, keeps its database in memory (gone after the first
client disconnects), exits 1 silently when a port is taken and leaves forked workers holding its
ports after a SIGKILL. So this module:

- runs pyjabber in a child process of its own session (process group), on uvloop (a TLS
  handshake race hangs the stock loop under load), with a file database in a run folder, bound
  to the one address it is given (loopback by default; pyjabber itself would bind its domain's
  address and the machine's LAN address), with the HTTP upload and
  admin server (fixed port 9090) never started, and no offline message store (a message to an
  agent that is not connected is dropped, as with Prosody's mod_offline disabled here);
- chooses free ports, or checks the one asked for, and says so clearly when it is taken;
- waits until the server accepts connections, and reports the server's own last log lines when
  it exits instead;
- stops the whole process group (SIGTERM, then SIGKILL after a grace period); the kernel sends
  the server SIGTERM when the process that started it dies, however it dies (`parent_death`).

Prosody (Debian's package) is started the same way from a generated configuration: the bound
address (loopback by default), free port, in-band registration, no s2s, Nagle off, a self-signed certificate for the host.

Senders (RFC 6120 section 8.1.2.1: the server MUST stamp or refuse a client's `from`): Prosody
stamps every stanza a client sends with the client's full JID; pyjabber 0.4.5 keeps any `from`
the client wrote (a client could send as `ams@localhost`), so the child process here wraps
pyjabber's client stanza handler to stamp it the same way (`stamp_senders`). On both servers an
agent's sender is therefore the account it authenticated as. In-band registration stays open:
an account is only an address, and admission to the platform needs the farm's join token
(magarro.platform.admission, docs/security.md).
Never run `prosody --version`: it starts a server from the system configuration.

The JID domain is the server's host name (`localhost` on loopback; the advertised host of
magarro.platform.bind_address otherwise): pyjabber silently drops messages between processes
whose domain differs from its `--host`, and the certificate names that host.

Run as a script, this module is the pyjabber child: `python -m magarro.platform.xmpp_server ...`.
"""

from __future__ import annotations

import argparse
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

from magarro.platform.bind_address import LOOPBACK, LOOPBACK_DOMAIN, WILDCARD, is_ip_address
from magarro.platform.parent_death import die_with_parent

DEFAULT_DOMAIN = LOOPBACK_DOMAIN
READY_FILE = "pyjabber.ready"
START_TIMEOUT_S = 20.0
STOP_GRACE_S = 3.0


class ServerError(RuntimeError):
    """An XMPP server that cannot be started, reached or used; the message is one clear line."""


class PortInUse(ServerError):
    pass


@dataclass(frozen=True, kw_only=True, slots=True)
class XmppEndpoint:
    """Where agents connect: the JID domain (also the TCP host name) and the client port."""

    domain: str
    port: int
    kind: str = "external"  # "pyjabber", "prosody" or "external"
    certificate: Path | None = None  # the server's self-signed TLS certificate, when we made it

    def jid(self, name: str) -> str:
        return f"{name}@{self.domain}"

    def unique_jid(self, prefix: str) -> str:
        """A JID never used before on this server (a reused JID after a restart loses messages)."""
        return self.jid(f"{prefix}-{uuid.uuid4().hex[:10]}")

    @staticmethod
    def password_for(jid: str) -> str:
        """A new random password for a new account `jid` (its creator keeps it: nothing can
        derive it). The platform's own accounts use `PlatformSecrets.password`."""
        return secrets.token_urlsafe(18)


def free_port(host: str = LOOPBACK) -> int:
    """A TCP port free on `host` right now (the kernel's choice)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        return sock.getsockname()[1]


def check_port_free(port: int, host: str = LOOPBACK, option: str = "--port") -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        # As the servers bind (asyncio, Prosody): connections of a server that just stopped,
        # left in TIME_WAIT, do not keep a restarted one off its port.
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((host, port))
        except OSError as error:
            raise PortInUse(f"port {port} on {host} is in use ({error.strerror}); "
                            f"choose another with {option}, or 0 for a free one") from None


def accepts_connections(host: str, port: int, timeout: float = 0.5) -> bool:
    try:
        with socket.create_connection((host, port), timeout=timeout):
            return True
    except OSError:
        return False


def wait_until_answering(host: str, port: int, timeout: float = 5.0) -> None:
    """Raise ServerError unless host:port accepts TCP connections within `timeout` seconds."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if accepts_connections(host, port):
            return
        time.sleep(0.05)
    raise ServerError(f"the XMPP server at {host}:{port} does not answer "
                      f"(no TCP connection within {timeout:g} s)")


def _tail(path: Path, lines: int = 5) -> str:
    try:
        text = path.read_text(errors="replace").strip().splitlines()
    except OSError:
        return ""
    return " | ".join(line.strip() for line in text[-lines:])


def _kill_group(pgid: int) -> None:
    try:
        os.killpg(pgid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


class _ChildServer:
    """A server process in its own session, stopped by process group."""

    name = "server"

    def __init__(self, run_dir: Path | str, *, domain: str = DEFAULT_DOMAIN, port: int = 0,
                 bind: str = LOOPBACK, cert_dir: Path | str | None = None):
        self.run_dir = Path(run_dir).resolve()
        self.domain = domain
        self.bind = bind  # the one address it listens on (0.0.0.0: all of them)
        # Kept across restarts when it is a state folder: agents elsewhere keep trusting a copy
        self.cert_dir = Path(cert_dir).resolve() if cert_dir else self.run_dir
        self.requested_port = port
        self.port = 0
        self.process: subprocess.Popen | None = None
        self.log_path = self.run_dir / f"{self.name}.log"

    @property
    def endpoint(self) -> XmppEndpoint:
        if not self.port:
            raise ServerError(f"{self.name} is not started")
        return XmppEndpoint(domain=self.domain, port=self.port, kind=self.name,
                            certificate=self.certificate)

    @property
    def certificate(self) -> Path:
        """The server's self-signed TLS certificate (PEM): what a client trusts to verify it."""
        return self.cert_dir / f"{self.domain}_cert.pem"

    def _choose_port(self) -> int:
        if self.requested_port:
            check_port_free(self.requested_port, self.bind)
            return self.requested_port
        return free_port(self.bind)

    def _command(self) -> list[str]:
        raise NotImplementedError

    def _ready(self) -> bool:
        return accepts_connections(LOOPBACK if self.bind == WILDCARD else self.bind, self.port)

    def start(self) -> XmppEndpoint:
        if self.process is not None:
            raise ServerError(f"{self.name} already started")
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.cert_dir.mkdir(mode=0o700, parents=True, exist_ok=True)
        self.port = self._choose_port()
        command = self._command()
        log = open(self.log_path, "wb")
        try:
            self.process = subprocess.Popen(command, cwd=self.run_dir, stdout=log,
                                            stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                            start_new_session=True,
                                            preexec_fn=die_with_parent())
        finally:
            log.close()
        deadline = time.monotonic() + START_TIMEOUT_S
        while time.monotonic() < deadline:
            code = self.process.poll()
            if code is not None:
                pgid, self.process = self.process.pid, None
                _kill_group(pgid)  # forked workers may outlive the leader
                raise ServerError(f"{self.name} exited with status {code} while starting "
                                  f"(port {self.port}): {_tail(self.log_path)}")
            if self._ready():
                return self.endpoint
            time.sleep(0.05)
        self.stop()
        raise ServerError(f"{self.name} did not accept connections on port {self.port} within "
                          f"{START_TIMEOUT_S:g} s; see {self.log_path}")

    def stop(self) -> None:
        """Stop the server and every process of its group within a few seconds."""
        process, self.process = self.process, None
        if process is None:
            return
        pgid = process.pid  # session leader: pgid == pid
        try:
            os.killpg(pgid, signal.SIGTERM)
        except ProcessLookupError:
            pass
        try:
            process.wait(timeout=STOP_GRACE_S)
        except subprocess.TimeoutExpired:
            pass
        _kill_group(pgid)  # forked workers may outlive the leader: whatever is left goes
        try:
            process.wait(timeout=STOP_GRACE_S)
        except subprocess.TimeoutExpired:
            pass

    def __enter__(self) -> XmppEndpoint:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


class EmbeddedServer(_ChildServer):
    """pyjabber in a child process: file database in `run_dir`, certificates in `cert_dir`."""

    name = "pyjabber"

    def __init__(self, run_dir: Path | str, *, domain: str = DEFAULT_DOMAIN, port: int = 0,
                 bind: str = LOOPBACK, cert_dir: Path | str | None = None):
        super().__init__(run_dir, domain=domain, port=port, bind=bind, cert_dir=cert_dir)
        self.db_path = self.run_dir / "pyjabber.db"
        self.s2s_port = 0

    def _command(self) -> list[str]:
        self.s2s_port = free_port(self.bind)
        (self.run_dir / READY_FILE).unlink(missing_ok=True)
        self_signed_certificate(self.cert_dir, self.domain)
        return [sys.executable, "-m", "magarro.platform.xmpp_server",
                "--domain", self.domain, "--bind", self.bind, "--client-port", str(self.port),
                "--server-port", str(self.s2s_port), "--database", str(self.db_path),
                "--certs", str(self.cert_dir), "--ready-file", str(self.run_dir / READY_FILE)]

    def _ready(self) -> bool:
        return (self.run_dir / READY_FILE).exists()


class ProsodyServer(_ChildServer):
    """Debian's Prosody from a generated configuration in `run_dir`."""

    name = "prosody"

    @staticmethod
    def available() -> bool:
        return shutil.which("prosody") is not None and shutil.which("openssl") is not None

    def _command(self) -> list[str]:
        if not self.available():
            raise ServerError("prosody (and openssl) not found: apt-get install prosody")
        data = self.run_dir / "prosody-data"
        data.mkdir(exist_ok=True)
        key, cert = self_signed_certificate(self.cert_dir, self.domain)
        config = self.run_dir / "prosody.cfg.lua"
        config.write_text(prosody_config(domain=self.domain, port=self.port, data_path=data,
                                         key=key, cert=cert, log_path=self.log_path,
                                         bind=self.bind))
        return ["prosody", "-F", "--config", str(config)]


def self_signed_certificate(folder: Path, domain: str) -> tuple[Path, Path]:
    """(key, certificate) for `domain` in `folder`, made with openssl unless already there.

    Named as pyjabber looks for them (`{domain}_key.pem`, `{domain}_cert.pem`). The certificate
    names the domain as clients check it: an IP SAN for an address (`ams@10.0.0.5` dials
    10.0.0.5 and checks that address), a DNS SAN for a name."""
    key, cert = folder / f"{domain}_key.pem", folder / f"{domain}_cert.pem"
    if key.exists() and cert.exists():
        return key, cert
    if shutil.which("openssl") is None:
        raise ServerError("openssl not found: apt-get install openssl")
    result = subprocess.run(
        ["openssl", "req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1",
         "-nodes", "-days", "3650", "-subj", f"/CN={domain}",
         "-addext", f"subjectAltName={'IP' if is_ip_address(domain) else 'DNS'}:{domain}",
         "-keyout", str(key), "-out", str(cert)],
        capture_output=True, text=True)
    if result.returncode != 0:
        raise ServerError(f"openssl could not make a certificate: {result.stderr.strip()}")
    key.chmod(0o600)  # the private key: owner only (the certificate is public)
    return key, cert


def prosody_config(*, domain: str, port: int, data_path: Path, key: Path, cert: Path,
                   log_path: Path, bind: str = LOOPBACK) -> str:
    """A Prosody 0.12 configuration for one server listening on `bind` (loopback by default)."""
    return f"""-- generated by magarro.platform.xmpp_server
run_as_root = true
pidfile = "{data_path}/prosody.pid"
data_path = "{data_path}"
interfaces = {{ "{bind}" }}
local_interfaces = {{ "{bind}" }}
c2s_ports = {{ {port} }}
c2s_direct_tls_ports = {{ }}
s2s_ports = {{ }}
http_ports = {{ }}
https_ports = {{ }}
component_ports = {{ }}
network_settings = {{ nagle = false }}
modules_enabled = {{ "roster", "saslauth", "tls", "disco", "ping", "register", "presence", "posix" }}
modules_disabled = {{ "s2s", "offline" }}
allow_registration = true
authentication = "internal_hashed"
storage = "internal"
c2s_require_encryption = true  -- the join token and passwords never cross in clear
log = {{ info = "{log_path}" }}
VirtualHost "{domain}"
    ssl = {{ key = "{key}", certificate = "{cert}" }}
"""


# ------------------------------------------------------------------------------------------------
# The pyjabber child process.

def stamp_senders(handler_class) -> None:
    """Makes pyjabber's client stanza handler stamp `from` with the stream's authenticated full
    JID on every message, presence and iq (RFC 6120 8.1.2.1), whatever the client wrote.

    `handler_class` is `pyjabber.stream.handlers.StanzaHandler` (one instance per client stream,
    created after resource binding, holding the bound JID as `_jid`); its subclasses serve
    server-to-server streams, whose senders are other servers' users, and are left alone."""
    if getattr(handler_class, "_magarro_stamps", False):
        return
    original = handler_class.feed

    async def feed(self, element):
        if type(self) is handler_class:
            element.attrib["from"] = str(self._jid)
        return await original(self, element)

    handler_class.feed = feed
    handler_class._magarro_stamps = True


def _serve_pyjabber(args: argparse.Namespace) -> int:
    import asyncio

    import uvloop
    from loguru import logger
    from pyjabber.server import Server
    from pyjabber.server_parameters import Parameters

    logger.remove()
    logger.add(sys.stderr, level=os.environ.get("MAGARRO_PYJABBER_LOG", "WARNING"),
               format="{time:HH:mm:ss.SSS} pyjabber {level}: {message}")
    params = Parameters(host=args.domain, client_port=args.client_port,
                        server_port=args.server_port, database_path=args.database,
                        cert_path=args.certs, message_persistence=False)
    server = Server(params)
    # One listening address, the one asked for: pyjabber binds its host name's address and the
    # LAN address otherwise (Server.start: host=[_host, _public_ip]); `_host` is read only there.
    server._public_ip = None
    server._host = args.bind
    # The HTTP upload/admin server binds the fixed port 9090 on start: never started here. The
    # upload plugin itself must stay configured: without it every client stream dies silently
    # after resource binding (PluginManager builds HTTPFieldUpload(), a singleton that only
    # Server.__init__ can first construct), and no stanza is ever routed.
    server._http_server = None
    from pyjabber.stream.handlers.StanzaHandler import StanzaHandler
    stamp_senders(StanzaHandler)

    def stop_group(*_) -> None:
        # SIGTERM (from the launcher, or the kernel when it died): pyjabber's forked workers go
        # with it, since they would hold the ports otherwise.
        os.killpg(os.getpgrp(), signal.SIGKILL)

    signal.signal(signal.SIGTERM, stop_group)

    async def main() -> None:
        serving = asyncio.ensure_future(server.start())
        ready = asyncio.ensure_future(server.ready.wait())
        done, _ = await asyncio.wait({serving, ready}, return_when=asyncio.FIRST_COMPLETED)
        if ready in done:
            Path(args.ready_file).write_text(str(os.getpid()))
            await serving
        else:
            ready.cancel()
            serving.result()

    try:
        uvloop.run(main())
    except SystemExit as error:
        return int(error.code or 0)
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="pyjabber child of magarro.platform")
    parser.add_argument("--domain", default=DEFAULT_DOMAIN)
    parser.add_argument("--bind", default=LOOPBACK)
    parser.add_argument("--client-port", type=int, required=True)
    parser.add_argument("--server-port", type=int, required=True)
    parser.add_argument("--database", required=True)
    parser.add_argument("--certs", required=True)
    parser.add_argument("--ready-file", required=True)
    return _serve_pyjabber(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
