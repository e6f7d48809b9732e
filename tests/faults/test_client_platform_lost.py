"""Issue 11, item 6 (the client's side, a server that lives on): when the farm process dies on
an external server, `render --xmpp` no longer waits out its 24 h timeout: the platform's
silence ends the work with a clear error within the client's patience. A real AMS and DF on
the session's server; the farm's services are scripted agents that answer, then stop."""

from __future__ import annotations

import asyncio
import time
import uuid

import pytest

from magarro.agents.client import ConnectionLost, RenderClient
from magarro.ontology.agent_management import ApService
from magarro.ontology.blackboard import ONTOLOGY_NAME as BLACKBOARD, BbRows
from magarro.ontology.rendering import (
    ONTOLOGY_NAME as RENDERING, BlobRef, RepositoryInfo, WorkRequest,
)
from magarro.platform.agent import FipaAgent
from magarro.platform.interaction import agree, inform
from magarro.platform.launcher import Platform

SCENE = BlobRef(url="http://127.0.0.1:1/blobs/" + "a" * 64, sha256="a" * 64, size=10)


async def test_render_client__farm_services_gone__work_ends_within_its_patience(
        embedded_xmpp, tmp_path, monkeypatch):
    monkeypatch.setenv("MAGARRO_TRACE", "")          # the Platform points it at its run folder
    xmpp, tag = embedded_xmpp, uuid.uuid4().hex[:6]
    services = {kind: FipaAgent(xmpp.unique_jid(kind), "pw", port=xmpp.port, recorder=None)
                for kind in ("master", "blackboard", "repository")}
    never = asyncio.Event()

    async def work(incoming):
        async def result():
            await never.wait()
        return agree(then=result)

    async def rows(incoming):
        return inform(BbRows(rows=(), total=0))

    async def where(incoming):
        return inform(RepositoryInfo(base_url="http://127.0.0.1:1", max_blob_bytes=1 << 20))

    services["master"].serve_requests(RENDERING, work)
    services["blackboard"].serve_queries(BLACKBOARD, rows)
    services["repository"].serve_queries(RENDERING, where)
    platform = Platform(xmpp=f"{xmpp.domain}:{xmpp.port}", run_dir=tmp_path,
                        ams_name=f"ams-{tag}", df_name=f"df-{tag}", extra_services=tuple(
                            ApService(name=k, type=k, addresses=(a.address,))
                            for k, a in services.items()))
    async with platform as up:
        for agent in services.values():
            await agent.start(auto_register=True)
        try:
            async with RenderClient(up.endpoint, ams=up.ams, token=up.join_token,
                                    patience=2.0) as client:
                rendering = asyncio.ensure_future(client.render(
                    WorkRequest(work_id="w-lost", scene=SCENE), timeout=3600))
                await asyncio.sleep(2.5)
                assert not rendering.done()          # a live platform: the work just runs
                for agent in services.values():      # the farm process dies
                    await agent.stop()
                gone = time.monotonic()
                with pytest.raises(ConnectionLost, match="stopped answering: its Blackboard"):
                    await asyncio.wait_for(rendering, 10)
                assert time.monotonic() - gone < 4.5
        finally:
            for agent in services.values():
                if agent.is_alive():
                    await agent.stop()
