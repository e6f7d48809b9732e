"""`magarro up` and `magarro demo`, and `Platform`, the reusable way to start the platform.

`Platform(...)` is an async context manager: it makes a run folder (under `runs/`), points the
trace at `RUN/trace.jsonl` (`MAGARRO_TRACE`, inherited by every agent process started after it),
starts the embedded XMPP server on loopback, or on the address `bind` names for agents on other
machines (magarro.platform.bind_address: the JID domain is then the advertised host), or checks
an existing one given by `xmpp=HOST[:PORT]`,
then the AMS and the DF, and on leaving stops them and the server, within a few seconds:

    async with Platform() as up:
        print(up.endpoint, up.ams, up.df, up.trace_path)

The MAgarRO render command starts the platform the same way and adds its own services to the
AMS's platform description (`extra_services`).

Secrets (magarro.platform.credentials): the platform's account passwords and its join token are
generated once and kept owner-only in `state_dir` (default: `RUN/state`): `secrets.json` and
`join-token`, and the embedded server's TLS key and certificate in `tls/` there. The AMS admits
the agents that present the token, the DF acts only for admitted agents
(magarro.platform.admission), and `magarro up` prints the token and the path of the embedded
server's TLS certificate, which a client trusts to verify the server.

Errors are `PlatformError`, one clear line each: a port in use, a server that does not answer,
a wrong password, a server that offers no login method the client may use.
`await platform.broken()` returns, with the reason, once the platform cannot work any more (its
server exited, the AMS or DF lost its connection): `magarro up` then exits 3.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import signal
import sys
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from magarro.platform.bind_address import AddressError, BindAddress, resolve_bind
from magarro.platform.credentials import PlatformSecrets, SecretsError
from magarro.platform.xmpp_server import (
    EmbeddedServer, ServerError, XmppEndpoint, wait_until_answering,
)

DEFAULT_XMPP_PORT = 5222


class PlatformError(RuntimeError):
    """The platform cannot start as asked; the message is one line for the user."""


def _existing(path: Path | str | None) -> Path | None:
    if path is None:
        return None
    if not Path(path).is_file():
        raise PlatformError(f"--ca-file {path}: no such file")
    return Path(path).resolve()


def parse_xmpp_address(text: str) -> tuple[str, int]:
    """`HOST[:PORT]` -> (host, port); the host is also the JID domain."""
    host, _, port = text.strip().rpartition(":") if ":" in text else (text.strip(), "", "")
    if not host:
        raise PlatformError(f"--xmpp {text!r}: expected HOST or HOST:PORT")
    if not port:
        return host, DEFAULT_XMPP_PORT
    if not port.isdigit() or not 0 < int(port) < 65536:
        raise PlatformError(f"--xmpp {text!r}: the port must be a number from 1 to 65535")
    return host, int(port)


def new_run_dir(root: Path | str = "runs", prefix: str = "run") -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    path = Path(root) / f"{prefix}-{stamp}-{uuid.uuid4().hex[:6]}"
    path.mkdir(parents=True, exist_ok=False)
    return path.resolve()


@dataclass(frozen=True, kw_only=True, slots=True)
class PlatformInfo:
    """What a started platform offers: where to connect and whom to ask."""

    endpoint: XmppEndpoint
    ams: str
    df: str
    run_dir: Path
    trace_path: Path
    name: str
    join_token: str = ""
    token_file: Path | None = None
    certificate: Path | None = None  # the embedded server's self-signed TLS certificate


@dataclass(kw_only=True)
class Platform:
    """The FIPA platform of one run: XMPP server (own or existing), AMS and DF.

    `xmpp`: `HOST[:PORT]` of an existing server; otherwise the embedded server starts on
    `bind` (default loopback), on `port` (0: a free one), for the JID domain `advertise` or the
    bound address (magarro.platform.bind_address). `password`: the AMS's and DF's, for accounts an
    operator made on `xmpp` (default: generated from the secrets in `state_dir`).
    `ams_name`/`df_name`: local parts of their JIDs (tests sharing a server use unique ones).
    `heartbeat_timeout`: an agent not heard from for this long is gone (pyjabber never tells).
    """

    run_dir: Path | str | None = None
    state_dir: Path | str | None = None
    ca_file: Path | str | None = None   # the certificate of the server at `xmpp`, to verify it
    runs_root: Path | str = "runs"
    xmpp: str | None = None
    password: str | None = None
    port: int = 0
    bind: str | None = None
    advertise: str | None = None
    ams_name: str = "ams"
    df_name: str = "df"
    name: str = "magarro"
    heartbeat_timeout: float = 10.0
    default_lease: float = 60.0
    extra_services: tuple = ()
    _server: EmbeddedServer | None = field(default=None, init=False)
    _agents: list = field(default_factory=list, init=False)
    secrets: PlatformSecrets | None = field(default=None, init=False)
    ams: object = field(default=None, init=False)
    info: PlatformInfo | None = field(default=None, init=False)

    async def __aenter__(self) -> PlatformInfo:
        try:
            return await self._start()
        except BaseException:
            await self._stop()
            raise

    async def __aexit__(self, *exc) -> None:
        await self._stop()

    @property
    def address(self) -> BindAddress:
        try:
            return resolve_bind(self.bind, self.advertise)
        except AddressError as error:
            raise PlatformError(str(error)) from None

    async def _start(self) -> PlatformInfo:
        address = self.address
        run_dir = Path(self.run_dir).resolve() if self.run_dir else new_run_dir(self.runs_root)
        run_dir.mkdir(parents=True, exist_ok=True)
        state_dir = Path(self.state_dir or run_dir / "state")
        try:
            self.secrets = PlatformSecrets.load_or_create(state_dir)
        except (SecretsError, OSError) as error:
            raise PlatformError(str(error)) from None
        trace_path = run_dir / "trace.jsonl"
        os.environ["MAGARRO_TRACE"] = str(trace_path)  # inherited by agent processes
        from magarro.platform.tracing import TraceRecorder
        with TraceRecorder(trace_path) as recorder:
            recorder.run(run_dir.name, self.name)
        if self.xmpp:
            host, port = parse_xmpp_address(self.xmpp)
            try:
                await asyncio.to_thread(wait_until_answering, host, port, 3.0)
            except ServerError as error:
                raise PlatformError(str(error)) from None
            endpoint = XmppEndpoint(domain=host, port=port, kind="external",
                                    certificate=_existing(self.ca_file))
        else:
            # The certificate stays with the secrets: a farm restarted with the same --state
            # keeps it, and the copies agents on other machines trust stay valid.
            self._server = EmbeddedServer(run_dir, domain=address.host, port=self.port,
                                          bind=address.bind, cert_dir=state_dir / "tls")
            try:
                endpoint = await asyncio.to_thread(self._server.start)
            except ServerError as error:
                self._server = None
                raise PlatformError(str(error)) from None
        ams_jid, df_jid = endpoint.jid(self.ams_name), endpoint.jid(self.df_name)
        await self._start_services(endpoint, ams_jid, df_jid)
        certificate = endpoint.certificate
        self.info = PlatformInfo(endpoint=endpoint, ams=ams_jid, df=df_jid, run_dir=run_dir,
                                 trace_path=trace_path, name=self.name,
                                 join_token=self.secrets.join_token,
                                 token_file=self.secrets.token_file, certificate=certificate)
        return self.info

    async def broken(self, also=(), period: float = 0.5) -> str:
        """Waits until the platform cannot work any more: its embedded server exited, or the
        AMS, the DF or one of `also` (agents) lost its XMPP connection; the reason, one line.
        Polled: the server is a child process, whose exit no event of this loop reports."""
        while True:
            process = getattr(self._server, "process", None)
            if process is not None and process.poll() is not None:
                return (f"the embedded XMPP server exited with status {process.returncode}; "
                        f"see {self._server.log_path}")
            for agent in (*self._agents, *also):
                event = getattr(agent.client, "disconnected_event", None)
                if event is not None and event.is_set():
                    return f"{agent.jid} lost its connection to the XMPP server"
            await asyncio.sleep(period)

    def _password(self, jid: str) -> str:
        return self.password if self.password is not None else self.secrets.password(jid)

    async def _start_services(self, endpoint: XmppEndpoint, ams_jid: str, df_jid: str) -> None:
        from magarro.platform.ams import AmsAgent
        from magarro.platform.df import DfAgent
        from magarro.ontology.agent_management import ApService

        services = (ApService(name="df", type="fipa-df", addresses=(df_jid,)),
                    ApService(name="ams", type="fipa-ams", addresses=(ams_jid,)),
                    *self.extra_services)
        ams = AmsAgent(ams_jid, self._password(ams_jid), port=endpoint.port, df=df_jid,
                       platform_name=self.name, services=services,
                       heartbeat_timeout=self.heartbeat_timeout,
                       join_token=self.secrets.join_token)
        df = DfAgent(df_jid, self._password(df_jid), port=endpoint.port, trusted=(ams_jid,),
                     default_lease=self.default_lease, admission=ams)
        self.ams = ams
        for agent in (df, ams):
            try:
                await start_agent(agent, endpoint)
            except PlatformError as error:
                if self.password is None and "wrong password" in str(error):
                    raise PlatformError(
                        f"{error}; the platform's passwords come from the secrets in "
                        f"{self.secrets.path.parent}: an account an earlier farm made with "
                        "other secrets keeps its password (start with that farm's --state, or "
                        "choose other names)") from None
                raise
            self._agents.append(agent)

    async def _stop(self) -> None:
        for agent in reversed(self._agents):
            try:
                await asyncio.wait_for(agent.stop(), 3.0)
            except Exception:  # noqa: BLE001 (stopping: go on with the rest)
                pass
        self._agents.clear()
        if self._server is not None:
            server, self._server = self._server, None
            await asyncio.to_thread(server.stop)


def _watch_login(agent, certificate: Path | None) -> dict:
    """What the server said at login, filled in while `agent.start` connects: SPADE reports
    every login failure as one `AuthenticationFailure`, and "wrong password" is only one cause.
    slixmpp fires `no_auth` when the server offers no SASL mechanism it will use (over a stream
    without TLS it uses none), `failed_auth` with the server's condition otherwise. The agent's
    `_async_connect` (where SPADE makes the client and connects) is wrapped to listen, and,
    with a `certificate`, to make the client verify the server against it."""
    seen: dict = {}
    connect = agent._async_connect

    def tls_failed(error) -> None:
        seen.setdefault("tls", str(error))
        agent.client.disconnect()  # slixmpp leaves that to whoever handles the event

    async def connect_and_watch() -> None:
        client = agent.client
        if certificate is not None:
            client.ssl_context.load_verify_locations(cafile=str(certificate))
        client.add_event_handler("no_auth", lambda _: seen.setdefault("no-mechanism", True))
        client.add_event_handler("failed_auth", lambda stanza: seen.setdefault(
            "condition", _condition(stanza)))
        client.add_event_handler("ssl_invalid_chain", tls_failed)
        await connect()

    agent._async_connect = connect_and_watch
    return seen


def _condition(stanza) -> str:
    try:
        return str(stanza["condition"]) or "not-authorized"
    except (KeyError, TypeError):
        return "not-authorized"


def login_failure(agent, endpoint: XmppEndpoint, seen: dict) -> str:
    """The one-line reason a login failed, from what `_watch_login` saw."""
    where = f"{endpoint.domain}:{endpoint.port}"
    if seen.get("no-mechanism"):
        offered = sorted(getattr(agent.client.plugin.get("feature_mechanisms", None), "mech_list",
                                 ()) or ())
        return (f"{agent.jid} cannot log in to {where}: no appropriate login method (the server "
                f"offers {', '.join(offered) or 'none'}, none of which the client uses over a "
                "stream without TLS: enable TLS on the server, with a certificate for "
                f"{endpoint.domain})")
    condition = seen.get("condition") or "not-authorized"
    return (f"wrong password for {agent.jid} on {where} (the server refused to authenticate it: "
            f"{condition})")


async def start_agent(agent, endpoint: XmppEndpoint, timeout: float = 15.0) -> None:
    """Starts a SPADE agent, turning SPADE's failures into one-line PlatformErrors. When the
    endpoint names the server's certificate, the agent verifies the server with it (TLS, host
    name checked); otherwise, as SPADE does by default, it does not verify."""
    from spade.agent import AuthenticationFailure, DisconnectedException

    if endpoint.certificate is not None:
        agent.verify_security = True
    seen = _watch_login(agent, endpoint.certificate)
    try:
        await asyncio.wait_for(agent.start(auto_register=True), timeout)
    except AuthenticationFailure:
        raise PlatformError(login_failure(agent, endpoint, seen)) from None
    except DisconnectedException:
        if "tls" in seen:
            raise PlatformError(f"the XMPP server at {endpoint.domain}:{endpoint.port} is not "
                                f"the one {endpoint.certificate} certifies: {seen['tls']}"
                                ) from None
        raise PlatformError(f"the XMPP server at {endpoint.domain}:{endpoint.port} closed the "
                            f"connection of {agent.jid}") from None
    except asyncio.TimeoutError:
        raise PlatformError(f"{agent.jid} could not connect to {endpoint.domain}:"
                            f"{endpoint.port} within {timeout:g} s") from None


# ------------------------------------------------------------------------------------------------
# Commands.

def register(subparsers) -> None:
    up = subparsers.add_parser("up", help="start the FIPA platform: XMPP server, AMS and DF")
    _platform_options(up)
    up.set_defaults(run=run_up)
    demo = subparsers.add_parser("demo", help="platform demonstration: AMS, DF, contract net")
    _platform_options(demo)
    demo.set_defaults(run=run_demo)


def _platform_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--xmpp", metavar="HOST[:PORT]",
                        help="use this existing XMPP server instead of the embedded one")
    parser.add_argument("--password", help="password of the AMS and DF on --xmpp")
    parser.add_argument("--ca-file", type=Path, help="the --xmpp server's certificate (PEM): "
                        "the platform's agents verify the server with it")
    parser.add_argument("--port", type=int, default=0,
                        help="client port of the embedded server (default: a free one)")
    bind_options(parser)
    parser.add_argument("--runs", default="runs", help="folder of run folders (default: runs)")
    parser.add_argument("--ams-name", default="ams", help="local part of the AMS's JID")
    parser.add_argument("--df-name", default="df", help="local part of the DF's JID")
    parser.add_argument("--state", type=Path,
                        help="folder of the platform's secrets (secrets.json, join-token), kept "
                             "across restarts (default: RUN/state)")
    parser.add_argument("--heartbeat-timeout", type=float, default=10.0,
                        help="seconds of silence after which an agent is gone (default 10)")


def bind_options(parser: argparse.ArgumentParser) -> None:
    """`--bind` and `--advertise`, shared by `up`, `demo` and `serve` (docs/multi-host.md)."""
    parser.add_argument("--bind", metavar="ADDRESS", help="listen on this IPv4 address of this "
                        "machine, for agents on other machines (default 127.0.0.1: this machine "
                        "only); 0.0.0.0 needs --advertise")
    parser.add_argument("--advertise", metavar="HOST", help="the host name or address agents "
                        "dial (default: the --bind address); it is the JID domain, the name on "
                        "the server's certificate and the host of blob URLs")


def _platform_from(args) -> Platform:
    if args.port and not 0 < args.port < 65536:
        raise PlatformError(f"--port {args.port}: expected 1 to 65535, or 0 for a free port")
    if args.heartbeat_timeout <= 0:
        raise PlatformError("--heartbeat-timeout must be positive")
    return Platform(xmpp=args.xmpp, password=args.password, port=args.port,
                    bind=args.bind, advertise=args.advertise, runs_root=args.runs, state_dir=getattr(args, "state", None),
                    ca_file=getattr(args, "ca_file", None), ams_name=args.ams_name, df_name=args.df_name,
                    heartbeat_timeout=args.heartbeat_timeout)


def _run_async(main, name: str = "magarro") -> int:
    """Runs `main()` on uvloop; PlatformError -> exit 2. SIGINT or SIGTERM cancels it (so its
    `async with` blocks stop what they started) and the exit status is 128 + the signal (130,
    143), with one line saying so."""
    import uvloop

    stopped_by: list[int] = []

    async def guarded() -> int:
        task = asyncio.current_task()
        loop = asyncio.get_running_loop()

        def stop(sig: int) -> None:
            if not stopped_by:
                stopped_by.append(sig)
                task.cancel()

        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop, sig)
        try:
            return await main()
        except asyncio.CancelledError:
            if not stopped_by:
                raise
            return 128 + stopped_by[0]

    try:
        code = uvloop.run(guarded())
    except PlatformError as error:
        print(f"{name}: {error}", file=sys.stderr)
        return 2
    if stopped_by:
        print(f"{name}: stopped by {signal.Signals(stopped_by[0]).name}; everything it started "
              "was stopped", file=sys.stderr, flush=True)
    return code


def run_up(args) -> int:
    async def main() -> int:
        platform = _platform_from(args)
        async with platform as up:
            print(f"platform up: xmpp={up.endpoint.domain}:{up.endpoint.port} ams={up.ams} "
                  f"df={up.df} run={up.run_dir} trace={up.trace_path} "
                  f"token-file={up.token_file} certificate={up.certificate or 'external'}",
                  flush=True)
            print(admission_lines(up), flush=True)
            try:
                reason = await platform.broken()
            finally:
                print("platform stopping", flush=True)
        print(f"magarro up: {reason}; stopping (exit 3)", file=sys.stderr, flush=True)
        return 3

    return _run_async(main)


def admission_lines(up: PlatformInfo) -> str:
    """What `up` and `serve` print for the operator: the join token and how agents use it."""
    return (f"join token: {up.join_token}\n"
            f"  agents join with --token-file {up.token_file} (owner-only; or --token, or "
            f"$MAGARRO_JOIN_TOKEN); whoever holds it may render for this farm and submit works")


def run_demo(args) -> int:
    from magarro.platform.demo import demonstrate

    async def main() -> int:
        async with _platform_from(args) as up:
            print(f"platform up: ams={up.ams} df={up.df} run={up.run_dir}", flush=True)
            await demonstrate(up)
        print(f"demo done; trace: {up.trace_path}\n"
              f"  see it: magarro trace show {up.trace_path}", flush=True)
        return 0

    return _run_async(main)
