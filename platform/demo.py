"""`magarro demo` (the platform alone, before the render workflow): one of each platform service.

1. A provider agent, in its own OS process, joins the platform knowing only the AMS's JID: it
   learns the DF from the AMS's platform description, registers with the AMS and offers a
   `demo-square` service at the DF (fipa-contract-net, ontology `magarro-demo`).
2. A client agent, in the launcher's process, finds it by a DF search and runs one contract-net
   round: cfp(task) -> propose(price) -> accept-proposal -> inform(result).
3. Every message lands in the run's trace (`MAGARRO_TRACE`), which the launcher names at the end.

Run as a script, this module is the provider process.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import signal
import subprocess
import sys

from magarro.ontology.language import Ontology, Term, register_ontology

SERVICE_TYPE = "demo-square"


class SquareTask(Term, tag="square-task"):
    number: int


class Price(Term, tag="price"):
    credits: float


class Squared(Term, tag="squared"):
    number: int
    square: int


DEMO = register_ontology(Ontology("magarro-demo", SquareTask, Price, Squared))


async def _provider(jid: str, port: int, ams: str) -> None:
    from magarro.ontology.agent_management import ServiceDescription
    from magarro.platform.agent import FipaAgent
    from magarro.platform.interaction import Incoming, failure, inform, propose, refuse
    from magarro.platform.admission import TOKEN_ENV
    from magarro.platform.membership import join
    from magarro.platform.xmpp_server import XmppEndpoint

    agent = FipaAgent(jid, XmppEndpoint.password_for(jid), port=port)

    async def on_cfp(incoming: Incoming):
        match incoming.content:
            case SquareTask(number=n) if abs(n) < 10**6:
                return propose(Price(credits=1.0 + len(str(abs(n)))))
            case _:
                return refuse()

    async def on_accept(incoming: Incoming):
        match incoming.content:
            case SquareTask(number=n):
                return inform(Squared(number=n, square=n * n))
            case _:
                return failure()

    agent.serve_contract_net(DEMO.name, on_cfp, on_accept)
    await agent.start(auto_register=True)
    await join(agent, ams, services=(ServiceDescription(
        type=SERVICE_TYPE, name="square", protocols=("fipa-contract-net",),
        ontologies=(DEMO.name,)),), lease=30.0, heartbeat=2.0,
        token=os.environ.get(TOKEN_ENV))
    print("joined", flush=True)
    stop = asyncio.Event()
    asyncio.get_running_loop().add_signal_handler(signal.SIGTERM, stop.set)
    await stop.wait()
    await agent.stop()


async def demonstrate(up, *, number: int = 12, timeout: float = 20.0) -> None:
    """Runs the demonstration on a started platform (`PlatformInfo`); raises on any failure."""
    from magarro.ontology.agent_management import DfAgentDescription, ServiceDescription
    from magarro.platform.agent import FipaAgent
    from magarro.platform.launcher import PlatformError, start_agent
    from magarro.platform.admission import TOKEN_ENV
    from magarro.platform.membership import join, search_df

    provider_jid = up.endpoint.unique_jid("provider")
    provider = subprocess.Popen(
        [sys.executable, "-m", "magarro.platform.demo", "--jid", provider_jid, "--port",
         str(up.endpoint.port), "--ams", up.ams], stdout=subprocess.PIPE, text=True,
        start_new_session=True, env={**os.environ, TOKEN_ENV: up.join_token})
    client_jid = up.endpoint.unique_jid("client")
    client = FipaAgent(client_jid, up.endpoint.password_for(client_jid), port=up.endpoint.port)
    try:
        line = await asyncio.wait_for(asyncio.to_thread(provider.stdout.readline), timeout)
        if not line.startswith("joined"):
            raise PlatformError("the demo provider process did not join the platform")
        print(f"1. {provider_jid} (pid {provider.pid}) registered with {up.ams} and offers "
              f"{SERVICE_TYPE} at {up.df}", flush=True)
        await start_agent(client, up.endpoint)
        await join(client, up.ams, token=up.join_token)  # the DF acts for admitted agents only
        found = await search_df(client, up.df, DfAgentDescription(services=(
            ServiceDescription(type=SERVICE_TYPE),)), max_results=5)
        if not found:
            raise PlatformError("the DF search found no demo provider")
        names = [entry.name for entry in found]
        print(f"2. {client.address} found by DF search: {', '.join(names)}", flush=True)

        def cheapest(proposals):
            best = min(proposals, key=lambda p: p.content.credits)
            return {best.sender: SquareTask(number=number)}  # accept, awarding the task

        outcome = await client.contract_net(names, SquareTask(number=number),
                                            ontology=DEMO.name, evaluate=cheapest,
                                            deadline=5.0, result_timeout=5.0)
        results = [incoming.content for incoming in outcome.results.values()]
        if not results or not isinstance(results[0], Squared):
            raise PlatformError(f"the contract net gave no result: {outcome}")
        price = next(iter(outcome.proposals.values())).content.credits
        print(f"3. contract net {outcome.conversation_id}: cfp square({number}) -> propose "
              f"{price:g} credits -> accept -> inform {results[0].square}", flush=True)
    finally:
        await client.stop()
        try:
            os.killpg(provider.pid, signal.SIGTERM)
            provider.wait(5)
        except (ProcessLookupError, subprocess.TimeoutExpired):
            os.killpg(provider.pid, signal.SIGKILL)


if __name__ == "__main__":
    import uvloop

    parser = argparse.ArgumentParser(description="the demo's provider agent process")
    parser.add_argument("--jid", required=True)
    parser.add_argument("--port", type=int, required=True)
    parser.add_argument("--ams", required=True)
    args = parser.parse_args()
    uvloop.run(_provider(args.jid, args.port, args.ams))
