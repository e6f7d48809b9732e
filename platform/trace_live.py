"""The live trace viewer: the viewer page served on loopback, fed by server-sent events.

`serve_live(trace_path)` starts an aiohttp server that follows the trace file as the platform's
processes append to it (polling, so it needs nothing but the file) and pushes each new or updated
message to every open page (`GET /` the page, `GET /events` the event stream). Messages are
joined as in a finished trace: a `recv` record updates the message its `send` record opened.
The checker runs again over what has arrived after each change (in a worker thread) and the pages
mark its violations; conversations still open are not reported while the run goes on.

Use from the launcher:

    server = await serve_live(trace_path)          # 127.0.0.1, a free port
    print(server.url)
    ...
    await server.close()
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

from aiohttp import web

from magarro.platform.trace_check import check_trace
from magarro.platform.trace_messages import (MessageJoiner, Trace, TraceMessage, TraceProblem,
                                             TraceRecord, parse_record)
from magarro.platform.trace_view import render_page, violations_by_message

BATCH = 2000  # messages per event at most, so a page never parses one huge event
HEARTBEAT_S = 15.0


class TraceFollower:
    """Reads the lines appended to a trace file since the last call; survives truncation.

    A line without its newline yet (a record being written) waits for the next call.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self.joiner = MessageJoiner()
        self.problems: list[TraceProblem] = []
        self._offset = 0
        self._partial = b""
        self._line = 0
        self._inode: int | None = None

    def poll(self) -> tuple[bool, list[TraceMessage]]:
        """(reset, messages new or changed since the last poll)."""
        try:
            stat = self.path.stat()
        except FileNotFoundError:
            return False, []
        reset = False
        if (self._inode is not None and stat.st_ino != self._inode) or stat.st_size < self._offset:
            self.__init__(self.path)  # the file was replaced or truncated: start again
            reset = True
        self._inode = stat.st_ino
        if stat.st_size == self._offset:
            return reset, []
        with self.path.open("rb") as stream:
            stream.seek(self._offset)
            chunk = stream.read(stat.st_size - self._offset)
        self._offset += len(chunk)
        data = self._partial + chunk
        lines = data.split(b"\n")
        self._partial = lines.pop()
        changed: dict[str, None] = {}
        for raw in lines:
            self._line += 1
            parsed = parse_record(raw.decode("utf-8", "replace"), self._line)
            if isinstance(parsed, TraceRecord):
                key = self.joiner.add(parsed)
                if key is not None:
                    changed[key] = None
            elif isinstance(parsed, TraceProblem):
                self.problems.append(parsed)
        return reset, [self.joiner.message(key) for key in changed]

    def snapshot(self) -> Trace:
        return Trace(messages=self.joiner.messages(), problems=tuple(self.problems))


def _event(name: str, data: object) -> bytes:
    return f"event: {name}\ndata: {json.dumps(data, separators=(',', ':'))}\n\n".encode()


class LiveFeed:
    """One follower shared by every open page; each page gets its own queue of events."""

    def __init__(self, path: str | os.PathLike, poll_interval: float,
                 check_interval: float = 1.0) -> None:
        self.follower = TraceFollower(path)
        self.poll_interval = poll_interval
        self.check_interval = check_interval  # the checker runs at most this often
        self.messages: dict[str, dict] = {}
        self.violations: dict[str, list[dict]] = {}
        self.clients: set[asyncio.Queue] = set()
        self._task: asyncio.Task | None = None

    def start(self) -> None:
        self._task = asyncio.get_running_loop().create_task(self._run())

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
        for queue in self.clients:
            queue.put_nowait(None)

    def _broadcast(self, event: bytes) -> None:
        for queue in self.clients:
            queue.put_nowait(event)

    def opening_events(self) -> list[bytes]:
        messages = list(self.messages.values())
        events = [_event("messages", messages[i:i + BATCH])
                  for i in range(0, len(messages), BATCH)]
        return events + [_event("violations", self.violations)]

    async def _run(self) -> None:
        loop = asyncio.get_running_loop()
        stale, checked_at = False, -float("inf")
        while True:
            try:
                reset, changed = self.follower.poll()
            except OSError:
                reset, changed = False, []
            if reset:
                self.messages.clear()
                self.violations = {}
                self._broadcast(_event("reset", {}))
            if changed:
                batch = [m.to_json() for m in changed]
                for item in batch:
                    self.messages[item["msg_id"]] = item
                for i in range(0, len(batch), BATCH):
                    self._broadcast(_event("messages", batch[i:i + BATCH]))
                stale = True
            if stale and loop.time() - checked_at >= self.check_interval:
                # Only this task touches the follower, so the worker thread may read it.
                marked = await asyncio.to_thread(self._violations)
                stale, checked_at = False, loop.time()
                if marked != self.violations:
                    self.violations = marked
                    self._broadcast(_event("violations", marked))
            await asyncio.sleep(self.poll_interval)

    def _violations(self) -> dict[str, list[dict]]:
        report = check_trace(self.follower.snapshot(), include_open=False)
        return violations_by_message(report)


FEED: web.AppKey[LiveFeed] = web.AppKey("feed", LiveFeed)


def make_live_app(trace_path: str | os.PathLike, *, title: str | None = None,
                  poll_interval: float = 0.2) -> web.Application:
    """The aiohttp application of the live viewer (start it with any aiohttp runner)."""
    feed = LiveFeed(trace_path, poll_interval)
    page = render_page({"title": title or f"live ACL trace: {Path(trace_path).name}",
                        "messages": [], "violations": {}, "live": "events"})

    async def index(request: web.Request) -> web.Response:
        return web.Response(text=page, content_type="text/html", charset="utf-8")

    async def events(request: web.Request) -> web.StreamResponse:
        response = web.StreamResponse(headers={"Content-Type": "text/event-stream",
                                               "Cache-Control": "no-cache"})
        await response.prepare(request)
        queue: asyncio.Queue = asyncio.Queue()
        for event in feed.opening_events():
            queue.put_nowait(event)
        feed.clients.add(queue)
        try:
            while True:
                try:
                    event = await asyncio.wait_for(queue.get(), HEARTBEAT_S)
                except asyncio.TimeoutError:
                    event = b": heartbeat\n\n"
                if event is None:
                    break
                await response.write(event)
        except (ConnectionResetError, asyncio.CancelledError):
            pass
        finally:
            feed.clients.discard(queue)
        return response

    async def on_startup(app: web.Application) -> None:
        feed.start()

    async def on_shutdown(app: web.Application) -> None:
        await feed.stop()

    app = web.Application()
    app[FEED] = feed
    app.router.add_get("/", index)
    app.router.add_get("/events", events)
    app.on_startup.append(on_startup)
    app.on_shutdown.append(on_shutdown)
    return app


@dataclass
class LiveServer:
    """A running live viewer: open `url` in a browser; `close()` stops it."""

    runner: web.AppRunner
    host: str
    port: int

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/"

    async def close(self) -> None:
        await self.runner.cleanup()


async def serve_live(trace_path: str | os.PathLike, host: str = "127.0.0.1", port: int = 0, *,
                     title: str | None = None, poll_interval: float = 0.2) -> LiveServer:
    """Serve the live viewer of `trace_path` (port 0: a free one); the file may not exist yet."""
    return await serve_app(make_live_app(trace_path, title=title, poll_interval=poll_interval),
                           host, port)


async def serve_app(app: web.Application, host: str, port: int) -> LiveServer:
    """Serve an aiohttp `app` on `host`:`port` (0: a free one); cleaned up if the bind fails."""
    runner = web.AppRunner(app, access_log=None, shutdown_timeout=1.0)
    await runner.setup()
    site = web.TCPSite(runner, host, port)
    try:
        await site.start()
    except OSError:
        await runner.cleanup()
        raise
    return LiveServer(runner=runner, host=host, port=runner.addresses[0][1])
