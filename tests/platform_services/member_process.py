"""An agent process for the multi-process tests: joins the platform with one service, then waits.

    python member_process.py --port P --jid J --ams A [--lease S] [--heartbeat S] [--type T]

Prints `joined <df-jid>` once registered with the AMS and the DF; runs until killed. The farm's
join token comes from `$MAGARRO_JOIN_TOKEN` (the conftest's `start_member` sets it).
"""

from __future__ import annotations

import argparse
import asyncio
import os
import secrets

import uvloop

from magarro.ontology.agent_management import ServiceDescription
from magarro.platform.agent import FipaAgent
from magarro.platform.membership import join


async def main(args) -> None:
    agent = FipaAgent(args.jid, secrets.token_urlsafe(18), port=args.port)
    await agent.start(auto_register=True)
    membership = await join(agent, args.ams, services=(ServiceDescription(
        type=args.type, name=args.jid.split("@")[0], protocols=("fipa-contract-net",)),),
        lease=args.lease, heartbeat=args.heartbeat, token=os.environ.get("MAGARRO_JOIN_TOKEN"))
    print("joined", membership.df, flush=True)
    await asyncio.Event().wait()


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("--port", type=int, required=True)
    parser.add_argument("--jid", required=True)
    parser.add_argument("--ams", required=True)
    parser.add_argument("--lease", type=float, default=30.0)
    parser.add_argument("--heartbeat", type=float, default=0.5)
    parser.add_argument("--type", default="render")
    uvloop.run(main(parser.parse_args()))
