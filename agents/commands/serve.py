"""`magarro serve`: keep a render farm running (platform, MAgarRO services, render agents).

It prints where the farm is (XMPP server, AMS, Master, Repository, trace, join-token file) and
serves until its XMPP server or a service connection is gone: then it exits
`EXIT_FARM_BROKEN` (3). Options are checked before SPADE is even imported
(`magarro.agents.render_options.check_serve`, exit 2). `--web PORT` adds the dashboard
(docs/dashboard.md).
"""

from __future__ import annotations

import sys
from pathlib import Path

EXIT_FARM_BROKEN = 3      # its XMPP server or a service connection is gone


def register(subparsers) -> None:
    from magarro.platform.launcher import bind_options

    parser = subparsers.add_parser(
        "serve", help="keep a render farm running: platform, MAgarRO services, render agents")
    parser.add_argument("--agents", type=int, default=0,
                        help="render agent processes to start on this machine (default 0)")
    parser.add_argument("--threads", type=int, help="CPU threads for all agents together")
    parser.add_argument("--xmpp", metavar="HOST[:PORT]",
                        help="use this existing XMPP server instead of the embedded one")
    bind_options(parser)
    parser.add_argument("--port", type=int, default=0, help="client port of the embedded XMPP "
                        "server (default: a free one; agents elsewhere and firewalls need it)")
    parser.add_argument("--repository-port", type=int, default=0, help="HTTP port of the "
                        "Repository, where agents fetch scenes and put tiles (default: a free one)")
    parser.add_argument("--password", help="password of the platform's own accounts on --xmpp, "
                        "if an operator made them (default: generated, kept in the state folder)")
    parser.add_argument("--ca-file", type=Path, help="the --xmpp server's certificate (PEM): "
                        "the farm's agents verify the server with it")
    parser.add_argument("--rules", type=Path, help="fuzzy rule file for the render agents")
    parser.add_argument("--variant", help="Mitsuba variant of the render agents")
    parser.add_argument("--state", type=Path, help="folder of the Blackboard, Repository and "
                        "Master state and of the farm's secrets (join token), kept across "
                        "restarts")
    parser.add_argument("--live", action="store_true", help="serve the live trace viewer")
    parser.add_argument("--web", type=int, metavar="PORT",
                        help="serve the dashboard (queue, previews, agents, trace, controls) "
                             "on this port (0: a free one); see docs/dashboard.md")
    parser.add_argument("--web-bind", default="127.0.0.1", metavar="HOST",
                        help="the dashboard's address (default loopback; any other address "
                             "requires the farm's join token of every request)")
    parser.set_defaults(run=run)


def run(args) -> int:
    from magarro.agents.render_options import OptionError, check_serve

    try:  # before SPADE and the farm are even imported
        check_serve(args)
    except OptionError as error:
        print(f"magarro serve: {error}", file=sys.stderr)
        return 2
    import contextlib

    from magarro.agents.farm import RenderFarm
    from magarro.platform.launcher import _run_async, admission_lines

    for option, port in (("--port", args.port), ("--repository-port", args.repository_port),
                         ("--web", args.web)):
        if port is not None and not 0 <= port < 65536:
            print(f"magarro: {option} {port}: expected 1 to 65535, or 0 for a free port",
                  file=sys.stderr)
            return 2

    async def main() -> int:
        async with RenderFarm(agents=args.agents, threads=args.threads, xmpp=args.xmpp,
                              bind=args.bind, advertise=args.advertise, port=args.port,
                              repository_port=args.repository_port, password=args.password,
                              ca_file=args.ca_file, rules=args.rules, variant=args.variant,
                              state_dir=args.state,
                              live_view=args.live) as farm, contextlib.AsyncExitStack() as stack:
            endpoint = farm.info.endpoint
            print(f"farm up: xmpp={endpoint.domain}:{endpoint.port} ams={farm.info.ams} "
                  f"master={farm.jids['master']} repository={farm.repository.base_url} "
                  f"agents={args.agents} run={farm.info.run_dir} "
                  f"trace={farm.info.trace_path} token-file={farm.info.token_file} "
                  f"certificate={farm.info.certificate or 'external'}", flush=True)
            print(admission_lines(farm.info), flush=True)
            if farm.live is not None:
                print(f"live trace viewer: {farm.live.url}", flush=True)
            if args.web is not None:
                from magarro.agents.dashboard import FarmDashboard
                try:
                    dashboard = await stack.enter_async_context(
                        FarmDashboard(farm, host=args.web_bind, port=args.web))
                except OSError as error:
                    print(f"magarro serve: --web {args.web_bind}:{args.web}: {error}",
                          file=sys.stderr)
                    return 1
                print(f"dashboard: {dashboard.url}", flush=True)
            try:
                reason = await farm.broken()
            finally:
                print("farm stopping", flush=True)
        print(f"magarro serve: {reason}; stopping (exit {EXIT_FARM_BROKEN})", file=sys.stderr,
              flush=True)
        return EXIT_FARM_BROKEN

    return _run_async(main, name="magarro serve")
