"""`magarro agent`: one Render agent in this process, until its XMPP connection ends.

    magarro agent --xmpp HOST:PORT --token-file FILE --ca-file CERT --ams ams@HOST
                  --name render-1 [--password P] [--threads N] [--rules FILE] [--variant V]
                  [--tag gpu --tag big-mem] [--cache-dir DIR] [--lease S]

It sets drjit's thread count, loads its rule file, benchmarks itself on first start (cached by
variant and threads under the cache folder) for its initial V_cp, connects (in-band
registration), joins the platform (AMS, DF) and serves until it is stopped (SIGINT/SIGTERM: exit
0). When its connection to the XMPP server drops (a server restart), it connects and joins again
with back-off (1, 2, 4, ... 30 s between tries) for up to `--reconnect` seconds, then exits 3 so
that a supervisor restarts it. A platform that does not let it join at the first try exits 2
with one line saying why.

Capabilities: its `render` service at the DF advertises the variant it runs, its threads (as
cores), this machine's memory and the `--tag`s, so that works that require a tag or a variant
(`magarro render --require-tag gpu`) are auctioned only to agents that have them.

SPADE connects to the JID's domain as the TCP host: `--domain` (default: the host of --xmpp)
must resolve to the server from this machine. A farm on another machine is started with
`--bind`/`--advertise` so that its host (the JID domain) is one this machine reaches
(docs/multi-host.md); then `--xmpp HOST:PORT --token-file F --ca-file C` is all it takes.

Admission (docs/security.md): the agent presents the farm's join token to the AMS, from
`--token-file` (owner-only, e.g. the `join-token` file `magarro serve` names), `--token`, or
`$MAGARRO_JOIN_TOKEN`; without it the AMS refuses it and it exits 2 saying so. Its XMPP
password is its own: `--password`, `$MAGARRO_XMPP_PASSWORD`, or one generated at its first start
and kept owner-only in its cache folder (`agents/NAME/password`), so a restarted agent logs in to
the account it registered. With `--ca-file` (the farm's certificate, which `magarro serve`
prints) it verifies the server before it logs in; without, it does not (SPADE's default).
"""

from __future__ import annotations

import argparse
import asyncio
import os
import signal
import sys
from pathlib import Path

EXIT_JOIN_FAILED = 2
EXIT_DISCONNECTED = 3


def register(subparsers) -> None:
    parser = subparsers.add_parser("agent", help="run one render agent (until disconnected)",
                                   description=__doc__.splitlines()[0])
    parser.add_argument("--xmpp", required=True, metavar="HOST[:PORT]",
                        help="the XMPP server (the host is the JID domain unless --domain)")
    parser.add_argument("--domain", help="JID domain (default: the host of --xmpp)")
    parser.add_argument("--ca-file", type=Path, help="the server's certificate (PEM; `magarro "
                        "serve` prints it): verify the server with it before sending the token")
    parser.add_argument("--ams", help="the AMS's JID (default: ams@DOMAIN)")
    parser.add_argument("--name", default="render-1", help="local part of this agent's JID")
    parser.add_argument("--token", help="the farm's join token (visible to `ps`: prefer "
                                          "--token-file or $MAGARRO_JOIN_TOKEN)")
    parser.add_argument("--token-file", type=Path, help="owner-only file holding the join "
                                                        "token (`magarro serve` names it)")
    parser.add_argument("--password", help="XMPP password (default: $MAGARRO_XMPP_PASSWORD, "
                                           "else generated once and kept in the cache folder)")
    parser.add_argument("--threads", type=int, default=os.cpu_count() or 1,
                        help="render threads (drjit thread count; default: all cores)")
    parser.add_argument("--rules", type=Path, help="fuzzy rule file (default: the shipped "
                                                    "path-tracing set)")
    parser.add_argument("--variant", help="Mitsuba variant (default: llvm_ad_rgb if usable)")
    parser.add_argument("--tag", action="append", default=[], type=tag, metavar="TAG",
                        help="a capability this agent advertises (repeatable: --tag gpu "
                             "--tag big-mem); works that require it go only to such agents")
    parser.add_argument("--cache-dir", type=Path, help="benchmark cache and scene folder "
                                                       "(default: $MAGARRO_CACHE_DIR or "
                                                       "TMP/magarro-cache)")
    parser.add_argument("--lease", type=float, default=60.0, help="DF lease in seconds "
                                                                  "(renewed at half of it)")
    parser.add_argument("--reconnect", type=float, default=300.0,
                        help="seconds to keep trying to connect and join again after the XMPP "
                             "connection dropped (default 300; 0: exit 3 at once)")
    parser.add_argument("--log-level", default="warning",
                        choices=("debug", "info", "warning", "error"),
                        help="info logs one line per conversation state change")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from magarro.platform.admission import TOKEN_ENV
    from magarro.platform.credentials import SecretsError, read_token
    from magarro.platform.launcher import PlatformError, parse_xmpp_address

    import logging

    logging.basicConfig(level=getattr(args, "log_level", "warning").upper(),
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    if args.threads < 1:
        print("magarro agent: --threads must be at least 1", file=sys.stderr)
        return EXIT_JOIN_FAILED
    try:
        host, port = parse_xmpp_address(args.xmpp)
        args.token = read_token(token=args.token, token_file=args.token_file, env=TOKEN_ENV)
        if args.ca_file is not None and not args.ca_file.is_file():
            raise PlatformError(f"--ca-file {args.ca_file}: no such file")
    except (PlatformError, SecretsError) as error:
        print(f"magarro agent: {error}", file=sys.stderr)
        return EXIT_JOIN_FAILED
    try:
        # uvloop: the standard loop's TLS handshake race (docs/measured-facts.md#xmpp-servers)
        import uvloop
        runner = uvloop.run
    except ImportError:
        runner = asyncio.run
    return runner(_serve(args, args.domain or host, port))


def backoff_delays(budget: float, *, first: float = 1.0, most: float = 30.0):
    """Seconds to wait before each new try: 1, 2, 4, ... `most`, while they fit in `budget`."""
    delay, spent = first, 0.0
    while spent + delay <= budget:
        yield delay
        spent += delay
        delay = min(most, delay * 2)


async def _serve(args: argparse.Namespace, domain: str, port: int) -> int:
    """`_serve_once`, and again with back-off after the connection dropped."""
    code = await _serve_once(args, domain, port)
    if code != EXIT_DISCONNECTED:
        return code
    for delay in backoff_delays(getattr(args, "reconnect", 0.0)):
        print(f"magarro agent {args.name}: connecting again in {delay:g} s", file=sys.stderr,
              flush=True)
        try:
            await asyncio.wait_for(_stop_requested().wait(), delay)
            return 0            # stopped while waiting
        except asyncio.TimeoutError:
            pass
        if not await _platform_answers(args, domain, port):
            continue
        code = await _serve_once(args, domain, port)
        if code not in (EXIT_DISCONNECTED, EXIT_JOIN_FAILED):  # server not back yet: again
            return code
    print(f"magarro agent {args.name}: gave up reconnecting after {args.reconnect:g} s",
          file=sys.stderr, flush=True)
    return EXIT_DISCONNECTED


async def _platform_answers(args: argparse.Namespace, domain: str, port: int) -> bool:
    """Whether the AMS answers again, asked by a throwaway agent of its own fresh JID. The
    render agent's own JID connects only then: pyjabber drops messages to a JID that
    disconnected from it and connected again, so a try while the platform was still starting
    would have left this agent deaf for good."""
    from magarro.platform.agent import FipaAgent
    from magarro.platform.launcher import PlatformError, start_agent
    from magarro.platform.membership import MembershipError, ask
    from magarro.platform.xmpp_server import XmppEndpoint
    from magarro.ontology.agent_management import GetDescription

    endpoint = XmppEndpoint(domain=domain, port=port, certificate=getattr(args, "ca_file", None))
    jid = endpoint.unique_jid(f"{args.name}-probe")
    probe = FipaAgent(jid, XmppEndpoint.password_for(jid), port=port, recorder=None)
    try:
        await start_agent(probe, endpoint, timeout=5.0)
        await ask(probe, args.ams or f"ams@{domain}", GetDescription(), timeout=5.0)
        return True
    except (PlatformError, MembershipError, OSError):
        return False
    finally:
        try:
            await asyncio.wait_for(probe.stop(), 3.0)
        except Exception:  # noqa: BLE001 (a probe: nothing to keep)
            pass


_STOP: asyncio.Event | None = None


def _stop_requested() -> asyncio.Event:
    """Set by SIGINT or SIGTERM (handlers installed once, for every try)."""
    global _STOP
    if _STOP is None:
        _STOP = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, _STOP.set)
    return _STOP


async def _serve_once(args: argparse.Namespace, domain: str, port: int) -> int:
    import drjit as dr

    from magarro.agents.benchmark import benchmark, default_cache_dir
    from magarro.platform.membership import MembershipError
    from magarro.agents.render_agent import RenderAgent
    from magarro.platform.launcher import PlatformError, start_agent
    from magarro.agents.agent_processes import PASSWORD_ENV
    from magarro.platform.credentials import SecretsError
    from magarro.platform.xmpp_server import XmppEndpoint
    from magarro.render.variant import VariantError, select_variant
    from magarro.ontology.rendering import Capabilities
    from magarro.rules.expert import Expert

    def fail(line: str) -> int:
        print(f"magarro agent {args.name}: {line}", file=sys.stderr, flush=True)
        return EXIT_JOIN_FAILED

    dr.set_thread_count(args.threads)
    cache_dir = args.cache_dir or default_cache_dir()
    try:
        variant = select_variant(args.variant)
        expert = await asyncio.to_thread(Expert.from_file, args.rules)
        bench = await asyncio.to_thread(benchmark, variant=variant, threads=args.threads,
                                        cache_dir=cache_dir)
    except (VariantError, ValueError, OSError) as error:
        return fail(str(error))
    jid = f"{args.name}@{domain}"
    try:  # the account's password, kept beside the agent's other files in the cache
        password = args.password or os.environ.get(PASSWORD_ENV) or \
            own_password(cache_dir / "agents" / args.name)
    except (SecretsError, OSError) as error:
        return fail(str(error))
    capabilities = Capabilities(variant=variant, cores=args.threads,
                                memory_gib=memory_gib(), tags=tuple(dict.fromkeys(args.tag)))
    agent = RenderAgent(jid, password, port=port, ams=args.ams or f"ams@{domain}", vcp=bench.vcp,
                        expert=expert, work_dir=cache_dir, lease=args.lease,
                        threads=args.threads, token=args.token, capabilities=capabilities)
    endpoint = XmppEndpoint(domain=domain, port=port, certificate=args.ca_file)
    try:
        await start_agent(agent, endpoint)
    except PlatformError as error:
        return fail(str(error))
    try:
        try:
            await asyncio.wait_for(asyncio.shield(agent.joined), 30.0)
        except (MembershipError, asyncio.TimeoutError) as error:
            hint = "" if args.token else (" (no join token given: --token-file, --token or "
                                          "$MAGARRO_JOIN_TOKEN, as `magarro serve` printed)")
            return fail(f"could not join the platform: {error or 'no answer in 30 s'}{hint}")
        print(f"render agent {jid} up: V_cp {bench.vcp:.3f} ({'cached' if bench.cached else 'measured'}"
              f" benchmark {bench.seconds:.3f} s, {variant}, {args.threads} threads), rules "
              f"{expert.name}" + (f", tags {' '.join(capabilities.tags)}" if capabilities.tags
                                  else ""), flush=True)
        return await _until_stopped_or_disconnected(agent)
    finally:
        try:
            await asyncio.wait_for(agent.stop(), 5.0)
        except Exception:  # noqa: BLE001 (leaving anyway)
            pass


TAG_PATTERN = r"[a-z0-9][a-z0-9._-]{0,31}"   # the ontology's `tag` (magarro-rendering)


def tag(text: str) -> str:
    """An argparse type: a capability tag, lower case, as the ontology allows it."""
    import re

    if not re.fullmatch(TAG_PATTERN, text):
        raise argparse.ArgumentTypeError(f"{text!r} is not a tag: lower-case letters, digits, "
                                         "'.', '_' or '-', at most 32, starting with a letter "
                                         "or digit")
    return text


def memory_gib() -> float:
    """This machine's physical memory in GiB (0 where the system does not say)."""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    except (ValueError, OSError, AttributeError):
        return 0.0


def own_password(folder: Path) -> str:
    """This agent's XMPP password: made at its first start, then read (owner-only file)."""
    from magarro.platform.credentials import new_secret, read_private, write_private

    path = folder / "password"
    if not path.exists():
        write_private(path, new_secret() + "\n")
    return read_private(path)


async def _until_stopped_or_disconnected(agent) -> int:
    stopped = _stop_requested()
    disconnected = asyncio.ensure_future(agent.client.disconnected_event.wait())
    stop = asyncio.ensure_future(stopped.wait())
    done, pending = await asyncio.wait({disconnected, stop}, return_when=asyncio.FIRST_COMPLETED)
    for task in pending:
        task.cancel()
    if disconnected in done:
        print(f"render agent {agent.address}: XMPP connection lost", file=sys.stderr,
              flush=True)
        return EXIT_DISCONNECTED
    return 0
