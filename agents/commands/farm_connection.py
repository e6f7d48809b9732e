"""What the queue's commands share: the served farm's address and join token, and one client.

`magarro submit`, `status`, `cancel`, `pause`, `resume` and `retry` each talk to the Master of a
`magarro serve` farm through its magarro-farm ontology (docs/ontology-farm.md), as a client
admitted with the farm's join token. Exit status of each: 0, 1 (refused, failed, unreachable),
2 (bad arguments).
"""

from __future__ import annotations

import sys
from pathlib import Path


def connection_arguments(parser) -> None:
    parser.add_argument("--xmpp", metavar="HOST[:PORT]", required=True,
                        help="the served farm's XMPP server (`magarro serve` prints it)")
    parser.add_argument("--ams", help="the AMS's JID (default ams@HOST)")
    parser.add_argument("--ca-file", type=Path, help="the server's certificate (PEM)")
    parser.add_argument("--token", help="the farm's join token (prefer --token-file)")
    parser.add_argument("--token-file", type=Path, help="file holding the join token")


def run_async(coroutine_factory) -> int:
    from magarro.platform.launcher import _run_async

    return _run_async(coroutine_factory)


def farm_endpoint(args):
    """(XmppEndpoint, join token) of the served farm that `--xmpp`, `--ca-file`, `--token`,
    `--token-file` (or $MAGARRO_JOIN_TOKEN) name; PlatformError, SecretsError or ValueError
    naming the option."""
    from magarro.platform.admission import TOKEN_ENV
    from magarro.platform.credentials import read_token
    from magarro.platform.launcher import parse_xmpp_address
    from magarro.platform.xmpp_server import XmppEndpoint

    host, port = parse_xmpp_address(args.xmpp)
    if args.ca_file is not None and not args.ca_file.is_file():
        raise ValueError(f"--ca-file {args.ca_file}: no such file")
    endpoint = XmppEndpoint(domain=host, port=port, kind="external", certificate=args.ca_file)
    return endpoint, read_token(token=args.token, token_file=args.token_file, env=TOKEN_ENV)


def farm_client(args):
    """A `RenderClient` (async context manager) of the served farm the options name."""
    from magarro.agents.client import RenderClient

    endpoint, token = farm_endpoint(args)
    return RenderClient(endpoint, ams=args.ams, token=token)


def fail(command: str, message: str, status: int = 1) -> int:
    print(f"magarro {command}: {message}", file=sys.stderr)
    return status
