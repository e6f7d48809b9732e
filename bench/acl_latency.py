"""Request/inform round trip between two OS processes, over the embedded server and over Prosody.

    .venv/bin/python bench/acl_latency.py [--exchanges 1000] [--servers embedded,prosody]

For each server: starts it on loopback (own process group, free port), starts a responder
agent in a second OS process that answers every fipa-request with an inform, then sends
`--exchanges` requests one after the other from this process and times each round trip
(request sent -> inform received). Two paths: `fipa`, the platform's own agents
(`FipaAgent.request` against `serve_requests`: protocol tables, ontology encoding and decoding,
one conversation behaviour per request; trace recording off), and `codec`, bare SPADE
behaviours with the codec only. Prints median, p99, round trips and messages (2 per round
trip) per second. The goal on the embedded server: median under 5 ms.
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


def _fipa_responder(jid: str, port: int):
    from magarro.platform.agent import FipaAgent
    from magarro.platform.demo import DEMO, SquareTask, Squared
    from magarro.platform.interaction import inform

    agent = FipaAgent(jid, "pw-bench", port=port, recorder=None)
    agent.recorder = None  # measure messaging, not the trace file

    async def answer(incoming):
        n = incoming.content.number if isinstance(incoming.content, SquareTask) else 0
        return inform(Squared(number=n, square=n * n))

    agent.serve_requests(DEMO.name, answer)
    return agent


async def _responder(jid: str, port: int, path: str) -> None:
    if path == "fipa":
        agent = _fipa_responder(jid, port)
    else:
        BenchAgent, Responder, _ = _agent_class()
        agent = BenchAgent(jid, "pw-bench", port, Responder())
    await agent.start(auto_register=True)
    print("ready", agent.client.boundjid.full, flush=True)
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    loop.add_signal_handler(signal.SIGTERM, stop.set)
    await stop.wait()
    await agent.stop()


async def _fipa_round_trips(endpoint, to: str, exchanges: int, warmup: int) -> list[float]:
    from magarro.platform.agent import FipaAgent
    from magarro.platform.demo import DEMO, SquareTask

    agent = FipaAgent(endpoint.unique_jid("bench-initiator"), "pw-bench", port=endpoint.port)
    agent.recorder = None
    await agent.start(auto_register=True)

    async def one(n: int) -> float:
        started = time.perf_counter()
        outcome = await agent.request(to, SquareTask(number=n), ontology=DEMO.name, timeout=5)
        elapsed = time.perf_counter() - started
        if not outcome.ok:
            raise RuntimeError(f"request {n}: {outcome.kind}")
        return elapsed

    try:
        for i in range(warmup):
            await one(-i)
        return [await one(i) for i in range(exchanges)]
    finally:
        await agent.stop()


async def _initiator(endpoint, exchanges: int, warmup: int, path: str) -> list[float]:
    BenchAgent, _, Initiator = _agent_class()
    responder_jid = endpoint.unique_jid("bench-responder")
    child = subprocess.Popen(
        [sys.executable, __file__, "--role", "responder", "--jid", responder_jid,
         "--port", str(endpoint.port), "--path", path], stdout=subprocess.PIPE, text=True,
        start_new_session=True)
    try:
        line = await asyncio.to_thread(child.stdout.readline)
        if not line.startswith("ready"):
            raise RuntimeError("the responder process did not start")
        if path == "fipa":
            return await _fipa_round_trips(endpoint, responder_jid, exchanges, warmup)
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


def _measure(kind: str, path: str, exchanges: int, warmup: int) -> dict:
    from magarro.platform.xmpp_server import EmbeddedServer, ProsodyServer

    cls = EmbeddedServer if kind == "embedded" else ProsodyServer
    with tempfile.TemporaryDirectory(prefix=f"bench-{kind}-") as folder:
        server = cls(Path(folder))
        endpoint = server.start()
        try:
            import uvloop
            started = time.perf_counter()
            times = uvloop.run(_initiator(endpoint, exchanges, warmup, path))
            wall = time.perf_counter() - started
        finally:
            server.stop()
    ms = sorted(t * 1000 for t in times)
    return {"server": kind, "path": path, "n": len(ms), "median_ms": statistics.median(ms),
            "p99_ms": ms[min(len(ms) - 1, int(0.99 * len(ms)))], "max_ms": ms[-1],
            "per_s": len(ms) / sum(times), "wall_s": wall}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--exchanges", type=int, default=1000)
    parser.add_argument("--warmup", type=int, default=50)
    parser.add_argument("--servers", default="embedded,prosody")
    parser.add_argument("--paths", default="fipa,codec",
                        help="fipa: FipaAgent.request and serve_requests (protocol table, "
                             "ontology decoding, one behaviour per conversation); codec: the "
                             "bare codec on SPADE behaviours")
    parser.add_argument("--path", default="fipa", help=argparse.SUPPRESS)
    parser.add_argument("--role", default="bench", help=argparse.SUPPRESS)
    parser.add_argument("--jid", help=argparse.SUPPRESS)
    parser.add_argument("--port", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role == "responder":
        import uvloop
        uvloop.run(_responder(args.jid, args.port, args.path))
        return 0
    if args.exchanges < 1:
        parser.error("--exchanges must be at least 1")
    rows = []
    for kind in [s.strip() for s in args.servers.split(",") if s.strip()]:
        if kind not in ("embedded", "prosody"):
            parser.error(f"unknown server {kind!r} (embedded, prosody)")
        for path in [p.strip() for p in args.paths.split(",") if p.strip()]:
            if path not in ("fipa", "codec"):
                parser.error(f"unknown path {path!r} (fipa, codec)")
            rows.append(_measure(kind, path, args.exchanges, args.warmup))
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    print(f"{os.cpu_count()} CPUs, load average {load} (the numbers are only as quiet as this)")
    print(f"{'server':<10} {'path':<6} {'exchanges':>9} {'median ms':>10} {'p99 ms':>8} "
          f"{'max ms':>8} {'round trips/s':>14} {'messages/s':>11}")
    for row in rows:
        print(f"{row['server']:<10} {row['path']:<6} {row['n']:>9} {row['median_ms']:>10.2f} "
              f"{row['p99_ms']:>8.2f} {row['max_ms']:>8.2f} {row['per_s']:>14.0f} "
              f"{2 * row['per_s']:>11.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
