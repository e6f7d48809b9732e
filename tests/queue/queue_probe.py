"""A farm's queue as a client sees it, in its own process (the test's own process may hold
another event loop's agents): polls queue-status until `--until EXPR` holds (EXPR sees `works`,
snake-case dicts by id, and `agents`), optionally cancels `--cancel ID` (repeatable) at once
from the same client, prints the last status as JSON.

    python queue_probe.py --xmpp ... --until 'works["w-1"]["state"] == "done"' --timeout 60
"""

import argparse
import asyncio
import json
import sys
import time

import msgspec

from magarro.agents.commands.farm_connection import connection_arguments, farm_client


def snake(value):
    """The term's kebab-case field names as Python names (work-id -> work_id)."""
    if isinstance(value, dict):
        return {k.replace("-", "_"): snake(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [snake(v) for v in value]
    return value


async def probe(args) -> dict:
    async with farm_client(args) as client:
        deadline = time.monotonic() + args.timeout
        while True:
            outcome = await client.queue_status()
            if not outcome.ok:
                raise SystemExit(f"queue-query: {outcome.kind} {outcome.reason}")
            status = snake(msgspec.to_builtins(outcome.content))
            works = {w["work_id"]: w for w in status.get("works", [])}
            agents = status.get("agents", [])
            if eval(args.until, {}, {"works": works, "agents": agents}):  # noqa: S307 (test)
                for work_id in args.cancel:
                    cancel = await client.control(work_id, "cancel")
                    if not cancel.ok or cancel.content.state != "cancelled":
                        raise SystemExit(f"cancel {work_id}: {cancel}")
                return status
            if time.monotonic() > deadline:
                raise SystemExit(f"not within {args.timeout} s: {args.until}\n{works}\n{agents}")
            await asyncio.sleep(0.3)


def main() -> None:
    parser = argparse.ArgumentParser()
    connection_arguments(parser)
    parser.add_argument("--until", default="True")
    parser.add_argument("--cancel", action="append", default=[])
    parser.add_argument("--timeout", type=float, default=60.0)
    args = parser.parse_args()
    print(json.dumps(asyncio.run(probe(args))))
    sys.stdout.flush()


if __name__ == "__main__":
    main()
