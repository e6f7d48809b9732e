"""`magarro cancel | pause | resume | retry ID --xmpp HOST:PORT ...`: control a queued work.

Each is one `control-work` request to the Master (docs/ontology-farm.md); it prints the work's
new state, or the Master's reason for refusing.
"""

from __future__ import annotations

from magarro.agents.commands.farm_connection import (
    connection_arguments, fail, farm_client, run_async,
)

ACTIONS = ("cancel", "pause", "resume", "retry")


def register(subparsers) -> None:
    for action in ACTIONS:
        parser = subparsers.add_parser(action, help=f"{action} a work of the served farm")
        parser.add_argument("work_id")
        connection_arguments(parser)
        parser.set_defaults(run=run_control, action=action)


def run_control(args) -> int:
    return run_async(lambda: _control(args))


async def _control(args) -> int:
    from magarro.ontology.farm import Done
    from magarro.platform.launcher import PlatformError

    try:
        async with farm_client(args) as client:
            outcome = await client.control(args.work_id, args.action)
    except (PlatformError, ValueError, OSError) as error:
        return fail(args.action, str(error))
    if not outcome.ok or not isinstance(outcome.content, Done):
        return fail(args.action, outcome.reason or f"{outcome.kind} {outcome.content}")
    print(f"work {args.work_id}: {outcome.content.state}", flush=True)
    return 0
