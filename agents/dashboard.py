"""The farm's dashboard: one page and a JSON API on aiohttp, fed by the Master's subscription.

`serve_dashboard(farm, host, port, token=..., trace_path=...)` serves:

| route | what |
|---|---|
| `GET /` | the page (agents/dashboard.html) |
| `GET /api/queue` | the last `queue-status` the Master sent (magarro-farm JSON, kebab-case) |
| `GET /api/works/ID` | one `work-status` of it |
| `GET /api/works/ID/preview.png` | its partially composed image (the Master's `preview`) |
| `GET /api/works/ID/frames/N.png` | a finished frame's image |
| `POST /api/works` | submit a work (JSON: `SceneSubmission`); 201 `{"work-id": ...}` |
| `POST /api/works/ID/ACTION` | cancel, pause, resume, retry |
| `GET /api/events` | server-sent events: `queue` with each new queue-status |
| `GET /trace/` | the live ACL trace viewer (`magarro.platform.trace_live`) |

`farm` is a `DashboardClient` (or anything with its methods): the server keeps only the last
queue-status the Master pushed and never reaches into the Master. Access (`check_access`): on a
loopback address everyone on this machine may look and act; bound elsewhere, every request must
carry the farm's join token. Controls must be JSON POSTs from this page's own origin, so that
another site open in the same browser cannot send them (a cross-origin JSON POST needs a CORS
preflight, which this server never grants).
"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import ipaddress
import json
from importlib import resources
from pathlib import Path
from typing import Protocol

import msgspec
from aiohttp import web

from magarro.agents.blob_store import BlobError
from magarro.agents.dashboard_client import ACTIONS, FarmError, SceneSubmission
from magarro.ontology.rendering import BlobRef
from magarro.platform.trace_live import LiveServer, make_live_app, serve_app

HEARTBEAT_S = 15.0
TOKEN_HEADER = "X-Magarro-Token"
TOKEN_COOKIE = "magarro-token"   # set once the page was opened with ?token=: the trace frame
                                 # and images then need nothing in their URLs
MAX_BODY = 64 * 1024   # a submission is a few hundred bytes


class Farm(Protocol):
    async def watch(self, on_status) -> None: ...
    async def submit_scene(self, submission: SceneSubmission) -> str: ...
    async def act(self, work_id: str, action: str) -> None: ...
    async def fetch(self, ref) -> bytes: ...


def is_loopback(host: str) -> bool:
    """`host` (an address, `[::1]`, or `localhost`) names this machine's loopback."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def check_access(*, loopback: bool, token: str, presented: str | None, method: str,
                 content_type: str, origin: str | None, host: str | None) -> str | None:
    """Why a request is refused, or None when it may go on (pure: the server's whole policy)."""
    if loopback and host is not None and not is_loopback(host.rpartition(":")[0] or host):
        # A site whose name its DNS points at 127.0.0.1 would be same-origin with us
        # (DNS rebinding): on loopback, only loopback names are served.
        return f"this dashboard serves loopback names only, not {host}"
    if not loopback and not (presented and hmac.compare_digest(presented, token)):
        return "this dashboard is bound beyond loopback: present the farm's join token " \
               f"({TOKEN_HEADER} header, or ?token= on the page's address)"
    if method == "POST":
        if content_type != "application/json":
            return "controls are JSON POSTs (Content-Type: application/json)"
        if origin is not None and host is not None and origin.split("://", 1)[-1] != host:
            return f"a control from another origin ({origin}) is refused"
    return None


def scene_refusal(submission: SceneSubmission, root: Path | None) -> str | None:
    """Why a submitted scene may not be read, or None. Beyond loopback the scene (every frame
    file of a sequence: they share its folder) must lie under `root`, the folder `serve` runs
    in, so that a token holder cannot make the farm read any file its user can read."""
    from magarro.scenes import BUILTINS

    if root is None or submission.scene in BUILTINS:
        return None
    path = (root / submission.scene).resolve()
    if not path.is_relative_to(root.resolve()):
        return f"scene {submission.scene}: beyond loopback, scenes must lie under {root}"
    return None


def status_json(term) -> object:
    """A magarro-farm term as the API shows it: its ontology encoding, `@type` included."""
    return msgspec.to_builtins(term)


class QueueFeed:
    """The last queue-status and the open event streams; each stream sees only the newest."""

    def __init__(self) -> None:
        self.status: dict | None = None
        self.version = 0
        self.changed = asyncio.Condition()

    def update(self, status) -> None:
        self.status = status_json(status)
        self.version += 1
        asyncio.get_running_loop().create_task(self._notify())

    async def _notify(self) -> None:
        async with self.changed:
            self.changed.notify_all()

    async def wait_newer(self, version: int, timeout: float) -> bool:
        async with self.changed:
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self.changed.wait_for(lambda: self.version > version),
                                       timeout)
        return self.version > version

    def work(self, work_id: str) -> dict | None:
        works = (self.status or {}).get("works", [])
        return next((w for w in works if w.get("work-id") == work_id), None)


FEED: web.AppKey[QueueFeed] = web.AppKey("queue-feed", QueueFeed)


async def _to_trace(request: web.Request) -> web.Response:
    raise web.HTTPFound("/trace/")


def make_dashboard_app(farm: Farm, *, token: str, loopback: bool,
                       trace_path: str | Path | None = None,
                       scene_root: Path | None = None) -> web.Application:
    """`scene_root`: submitted scene files must lie under it (None: anywhere)."""
    feed = QueueFeed()
    page = resources.files("magarro.agents").joinpath("dashboard.html").read_text("utf-8")
    blobs: dict[str, bytes] = {}   # sha256 -> bytes of the newest previews and frames

    @web.middleware
    async def guard(request: web.Request, handler):
        query_token = request.query.get("token")
        presented = (request.headers.get(TOKEN_HEADER) or query_token
                     or request.cookies.get(TOKEN_COOKIE))
        refusal = check_access(loopback=loopback, token=token, presented=presented,
                               method=request.method, content_type=request.content_type,
                               origin=request.headers.get("Origin"), host=request.host)
        if refusal:
            return web.json_response({"error": refusal}, status=403)
        try:
            response = await handler(request)
        except FarmError as error:
            return web.json_response({"error": str(error)}, status=error.status)
        if not loopback and query_token and not response.prepared:
            response.set_cookie(TOKEN_COOKIE, query_token, httponly=True, samesite="Strict")
        return response

    async def index(request: web.Request) -> web.Response:
        return web.Response(text=page, content_type="text/html", charset="utf-8")

    async def queue(request: web.Request) -> web.Response:
        if feed.status is None:
            raise FarmError("no queue-status from the Master yet", status=503)
        return web.json_response(feed.status)

    def work_of(request: web.Request) -> dict:
        work = feed.work(request.match_info["work_id"])
        if work is None:
            raise FarmError(f"no work {request.match_info['work_id']} in the queue", status=404)
        return work

    async def work(request: web.Request) -> web.Response:
        return web.json_response(work_of(request))

    async def image(ref: dict | None, what: str) -> web.Response:
        if not ref:
            raise FarmError(f"{what}: no image yet", status=404)
        data = blobs.get(ref["sha256"])
        if data is None:
            try:
                data = await farm.fetch(msgspec.convert(ref, BlobRef))
            except BlobError as error:   # e.g. a preview replaced and collected meanwhile
                raise FarmError(f"{what}: {error}", status=502) from None
            if len(blobs) > 64:
                blobs.clear()
            blobs[ref["sha256"]] = data
        return web.Response(body=data, content_type="image/png",
                            headers={"Cache-Control": "no-cache"})

    async def preview(request: web.Request) -> web.Response:
        return await image(work_of(request).get("preview"), "preview")

    async def frame(request: web.Request) -> web.Response:
        number = request.match_info["frame"]
        frames = work_of(request).get("frames", [])
        found = next((f for f in frames if str(f.get("frame")) == number), None)
        if found is None:
            raise FarmError(f"no frame {number} in this work", status=404)
        return await image(found.get("output-png"), f"frame {number}")

    async def submit(request: web.Request) -> web.Response:
        try:   # client_max_size bounds the body (413 beyond it)
            submission = SceneSubmission.from_json(await request.json())
        except (ValueError, TypeError) as error:
            raise FarmError(f"bad work: {error}", status=400) from None
        refusal = scene_refusal(submission, scene_root)
        if refusal:
            raise FarmError(refusal, status=403)
        work_id = await farm.submit_scene(submission)
        return web.json_response({"work-id": work_id}, status=201)

    async def control(request: web.Request) -> web.Response:
        action = request.match_info["action"]
        if action not in ACTIONS:
            raise FarmError(f"unknown control {action!r}: one of {', '.join(ACTIONS)}",
                            status=404)
        await farm.act(request.match_info["work_id"], action)
        return web.json_response({"work-id": request.match_info["work_id"], "done": action})

    async def events(request: web.Request) -> web.StreamResponse:
        response = web.StreamResponse(headers={"Content-Type": "text/event-stream",
                                               "Cache-Control": "no-cache"})
        await response.prepare(request)
        seen = 0
        try:
            while True:
                if await feed.wait_newer(seen, HEARTBEAT_S):
                    seen = feed.version
                    data = json.dumps(feed.status, separators=(",", ":"))
                    await response.write(f"event: queue\ndata: {data}\n\n".encode())
                else:
                    await response.write(b": heartbeat\n\n")
        except (ConnectionResetError, asyncio.CancelledError):
            pass
        return response

    async def on_startup(app: web.Application) -> None:
        await farm.watch(feed.update)

    app = web.Application(middlewares=[guard], client_max_size=MAX_BODY)
    app[FEED] = feed
    app.router.add_get("/", index)
    app.router.add_get("/api/queue", queue)
    app.router.add_get("/api/events", events)
    app.router.add_get("/api/works/{work_id}", work)
    app.router.add_get("/api/works/{work_id}/preview.png", preview)
    app.router.add_get("/api/works/{work_id}/frames/{frame}.png", frame)
    app.router.add_post("/api/works", submit)
    app.router.add_post("/api/works/{work_id}/{action}", control)
    if trace_path is not None:
        app.add_subapp("/trace/", make_live_app(trace_path, title="MAgarRO farm: ACL trace"))
        app.router.add_get("/trace", _to_trace)
    app.on_startup.append(on_startup)
    return app


async def serve_dashboard(farm: Farm, host: str = "127.0.0.1", port: int = 0, *, token: str,
                          trace_path: str | Path | None = None,
                          require_token: bool | None = None) -> LiveServer:
    """Serve the dashboard on host:port (port 0: a free one). Every request needs the token
    unless `host` is a loopback address (`require_token` overrides that, for tests)."""
    needs = not is_loopback(host) if require_token is None else require_token
    app = make_dashboard_app(farm, token=token, loopback=not needs, trace_path=trace_path,
                             scene_root=Path.cwd() if needs else None)
    return await serve_app(app, host, port)


class FarmDashboard:
    """The dashboard of a `RenderFarm` in this process: its client agent (admitted with the
    farm's token) and the web server, started and stopped together.

        async with FarmDashboard(farm, port=8080) as dashboard:
            print(dashboard.url)
    """

    def __init__(self, farm, *, host: str = "127.0.0.1", port: int = 0,
                 require_token: bool | None = None) -> None:
        self.farm, self.host, self.port = farm, host, port
        self.require_token = require_token
        self.client = None
        self.server: LiveServer | None = None

    @property
    def url(self) -> str:
        return self.server.url

    @property
    def feed(self) -> QueueFeed:
        return self.server.runner.app[FEED]

    async def __aenter__(self) -> FarmDashboard:
        from magarro.agents.dashboard_client import DashboardClient

        info = self.farm.info
        self.client = DashboardClient(info.endpoint, ams=info.ams, token=info.join_token)
        try:
            await self.client.__aenter__()
            self.server = await serve_dashboard(self.client, self.host, self.port,
                                                token=info.join_token,
                                                trace_path=info.trace_path,
                                                require_token=self.require_token)
        except BaseException:
            await self.client.close()
            raise
        return self

    async def __aexit__(self, *exc) -> None:
        if self.server is not None:
            await self.server.close()
        await self.client.close()
