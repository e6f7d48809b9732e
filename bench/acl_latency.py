"""Request/inform round trip between two OS processes, over the embedded server and over Prosody.

    .venv/bin/python bench/acl_latency.py [--exchanges 1000] [--servers embedded,prosody]

For each server: starts it on loopback (own process group, free port), starts a responder
agent in a second OS process that answers every fipa-request with an inform (the platform's
codec both ways, full JIDs so that SPADE cannot hand the object over in-process), then sends
`--exchanges` requests one after the other from this process and times each round trip
(send -> inform with matching in-reply-to received). Prints median, p99 and round trips per
second. The goal on the embedded server: median under 5 ms.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _agent_class():
    from spade.agent import Agent
    from spade.behaviour import CyclicBehaviour

    from magarro.platform.acl import AclMessage, Performative
    from magarro.platform.codec import from_spade, to_spade

    class Responder(CyclicBehaviour):
        async def run(self):
            msg = await self.receive(timeout=5)
            if msg is None:
                return
            request = from_spade(msg).acl
            reply = request.reply(Performative.INFORM, content=request.content,
                                  sender=str(self.agent.jid))
            for out in to_spade(reply):
                await self.send(out)

    class Initiator(CyclicBehaviour):
        def __init__(self):
            super().__init__()
            self.waiting: dict[str, asyncio.Future] = {}

        async def run(self):
            msg = await self.receive(timeout=5)
            if msg is None:
                return
            reply = from_spade(msg).acl
            future = self.waiting.pop(reply.in_reply_to, None)
            if future is not None and not future.done():
                future.set_result(reply)

        async def round_trip(self, to: str, index: int) -> float:
            key = f"r{index}"
            future = asyncio.get_running_loop().create_future()
            self.waiting[key] = future
            request = AclMessage(performative=Performative.REQUEST, sender=str(self.agent.jid),
                                 receivers=(to,), protocol="fipa-request",
                                 conversation_id=f"bench-{index}", reply_with=key,
                                 content='{"@type":"ping","n":%d}' % index, ontology="bench")
            started = time.perf_counter()
            for out in to_spade(request):
                await self.send(out)
            await asyncio.wait_for(future, 5)
            return time.perf_counter() - started

    class BenchAgent(Agent):
        def __init__(self, jid, password, port, behaviour):
            super().__init__(jid, password, port=port)
            self.behaviour = behaviour

        async def setup(self):
            self.add_behaviour(self.behaviour)

    return BenchAgent, Responder, Initiator


async def _responder(jid: str, port: int) -> None:
    BenchAgent, Responder, _ = _agent_class()
    agent = BenchAgent(jid, "pw-bench", port, Responder())
    await agent.start(auto_register=True)
    print("ready", agent.client.boundjid.full, flush=True)
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    loop.add_signal_handler(signal.SIGTERM, stop.set)
    await stop.wait()
    await agent.stop()


async def _initiator(endpoint, exchanges: int, warmup: int) -> list[float]:
    BenchAgent, _, Initiator = _agent_class()
    responder_jid = endpoint.unique_jid("bench-responder")
    child = subprocess.Popen(
        [sys.executable, __file__, "--role", "responder", "--jid", responder_jid,
         "--port", str(endpoint.port)], stdout=subprocess.PIPE, text=True,
        start_new_session=True)
    try:
        line = await asyncio.to_thread(child.stdout.readline)
        if not line.startswith("ready"):
            raise RuntimeError("the responder process did not start")
        behaviour = Initiator()
        jid = endpoint.unique_jid("bench-initiator")
        agent = BenchAgent(jid, "pw-bench", endpoint.port, behaviour)
        await agent.start(auto_register=True)
        to = responder_jid  # in another process: always over XMPP
        try:
            for i in range(warmup):
                await behaviour.round_trip(to, -1 - i)
            times = [await behaviour.round_trip(to, i) for i in range(exchanges)]
        finally:
            await agent.stop()
        return times
    finally:
        os.killpg(child.pid, signal.SIGTERM)
        try:
            child.wait(3)
        except subprocess.TimeoutExpired:
            os.killpg(child.pid, signal.SIGKILL)


def _measure(kind: str, exchanges: int, warmup: int) -> dict:
    from magarro.platform.xmpp_server import EmbeddedServer, ProsodyServer

    cls = EmbeddedServer if kind == "embedded" else ProsodyServer
    with tempfile.TemporaryDirectory(prefix=f"bench-{kind}-") as folder:
        server = cls(Path(folder))
        endpoint = server.start()
        try:
            import uvloop
            started = time.perf_counter()
            times = uvloop.run(_initiator(endpoint, exchanges, warmup))
            wall = time.perf_counter() - started
        finally:
            server.stop()
    ms = sorted(t * 1000 for t in times)
    return {"server": kind, "n": len(ms), "median_ms": statistics.median(ms),
            "p99_ms": ms[min(len(ms) - 1, int(0.99 * len(ms)))], "max_ms": ms[-1],
            "per_s": len(ms) / sum(times), "wall_s": wall}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--exchanges", type=int, default=1000)
    parser.add_argument("--warmup", type=int, default=50)
    parser.add_argument("--servers", default="embedded,prosody")
    parser.add_argument("--role", default="bench", help=argparse.SUPPRESS)
    parser.add_argument("--jid", help=argparse.SUPPRESS)
    parser.add_argument("--port", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role == "responder":
        import uvloop
        uvloop.run(_responder(args.jid, args.port))
        return 0
    if args.exchanges < 1:
        parser.error("--exchanges must be at least 1")
    rows = []
    for kind in [s.strip() for s in args.servers.split(",") if s.strip()]:
        if kind not in ("embedded", "prosody"):
            parser.error(f"unknown server {kind!r} (embedded, prosody)")
        rows.append(_measure(kind, args.exchanges, args.warmup))
    print(f"{'server':<10} {'exchanges':>9} {'median ms':>10} {'p99 ms':>8} {'max ms':>8} "
          f"{'round trips/s':>14}")
    for row in rows:
        print(f"{row['server']:<10} {row['n']:>9} {row['median_ms']:>10.2f} {row['p99_ms']:>8.2f} "
              f"{row['max_ms']:>8.2f} {row['per_s']:>14.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
