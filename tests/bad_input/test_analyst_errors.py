"""Issue 11, item 17: the Analyst's failures reach the Master (and so the user) as a typed
`magarro-error` term with the real reason, never as a bare string that the receiver could only
report as "not valid JSON ... (byte 0)". A real Analyst agent on the session's embedded server,
asked by a client agent; the scene blobs are served by a loopback HTTP server."""

from __future__ import annotations

import hashlib

import aiohttp
import pytest
from aiohttp import web

from magarro.agents.analyst import AnalystAgent
from magarro.agents.blob_store import BlobClient
from magarro.ontology.errors import ERROR_ONTOLOGY, Error
from magarro.ontology.rendering import ONTOLOGY_NAME as RENDERING, AnalyseScene, BlobRef, WorkRequest
from magarro.platform.agent import FipaAgent


@pytest.fixture
async def analyst_and_client(embedded_xmpp):
    session = aiohttp.ClientSession()
    analyst = AnalystAgent(embedded_xmpp.unique_jid("analyst"), "pw", blobs=BlobClient(session),
                           port=embedded_xmpp.port, recorder=None)
    client = FipaAgent(embedded_xmpp.unique_jid("asker"), "pw", port=embedded_xmpp.port,
                       recorder=None)
    for agent in (analyst, client):
        await agent.start(auto_register=True)
    yield analyst, client
    for agent in (client, analyst):
        await agent.stop()
    await session.close()


@pytest.fixture
async def blob_server():
    blobs: dict[str, bytes] = {}

    async def serve(request):
        data = blobs.get(request.match_info["sha"])
        return web.Response(body=data) if data is not None else web.Response(status=404)

    app = web.Application()
    app.router.add_get("/blobs/{sha}", serve)
    runner = web.AppRunner(app)
    await runner.setup()
    site = web.TCPSite(runner, "127.0.0.1", 0)
    await site.start()
    port = site._server.sockets[0].getsockname()[1]

    def put(data: bytes) -> BlobRef:
        sha = hashlib.sha256(data).hexdigest()
        blobs[sha] = data
        return BlobRef(url=f"http://127.0.0.1:{port}/blobs/{sha}", sha256=sha, size=len(data))

    yield put
    await runner.cleanup()


async def _analyse(client, analyst, scene: BlobRef):
    return await client.request(analyst.address, AnalyseScene(work_id="w-bad", scene=scene),
                                ontology=RENDERING, timeout=30)


def _typed_reason(outcome) -> str:
    assert outcome.kind == "failed"
    assert outcome.message.ontology == ERROR_ONTOLOGY
    assert isinstance(outcome.content, Error)
    assert "JSON" not in outcome.reason
    return outcome.reason


async def test_analyst__package_that_is_not_a_scene__failure_names_the_real_reason(
        analyst_and_client, blob_server):
    analyst, client = analyst_and_client
    outcome = await _analyse(client, analyst, blob_server(b"root:x:0:0:root:/root:/bin/bash\n"))
    reason = _typed_reason(outcome)
    assert reason.startswith("scene ") and "unavailable" in reason


async def test_analyst__scene_blob_missing__failure_names_the_repository_answer(
        analyst_and_client, blob_server):
    analyst, client = analyst_and_client
    ref = blob_server(b"gone")
    missing = BlobRef(url=ref.url.replace(ref.sha256, "0" * 64), sha256="0" * 64, size=4)
    reason = _typed_reason(await _analyse(client, analyst, missing))
    assert "404" in reason or "not found" in reason.lower()


async def test_analyst__not_an_analyse_scene__refused_with_a_typed_reason(analyst_and_client,
                                                                         blob_server):
    analyst, client = analyst_and_client
    outcome = await client.request(analyst.address, WorkRequest(work_id="w-x",
                                                                scene=blob_server(b"x")),
                                   ontology=RENDERING, timeout=10)
    assert outcome.kind == "refused" and isinstance(outcome.content, Error)
    assert "WorkRequest is not an analyse-scene request" in outcome.reason
