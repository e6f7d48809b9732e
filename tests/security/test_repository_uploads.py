"""Issue 11, item 5: the Repository takes no anonymous uploads, holds a total quota, and drops
what no work references.

The attack as the issue did it: PUT a blob (a 1 GB one was kept) with no credential at all. Now
uploads need the credential the Repository agent issues to admitted agents (in the ACL parameter
`X-upload-credential` of its answer to a `repository-query`), the store refuses what would pass
its quota (507), and its garbage collection removes unreferenced blobs. Run on both servers (the
credential is issued over XMPP); the store's own accounting is checked without a server.
"""

from __future__ import annotations

import hashlib
import json
import time

import aiohttp
import pytest

from magarro.agents.blob_store import BlobError, BlobFault, BlobStore


def _ams_register(me: str) -> dict:
    return {"@type": "register", "description": {"@type": "ams-agent-description", "name": me}}


async def _ask_repository(farm, client) -> dict:
    asked = client.send_acl(farm.jids["repository"], "query-ref",
                            json.dumps({"@type": "repository-query"}),
                            ontology="magarro-rendering", protocol="fipa-query")
    [reply] = await client.replies_to(asked)
    return reply


async def _put(url: str, data: bytes, credential: str | None = None) -> tuple[int, str]:
    headers = {"Authorization": f"Bearer {credential}"} if credential else {}
    async with aiohttp.ClientSession() as session:
        async with session.put(f"{url}/blobs/{hashlib.sha256(data).hexdigest()}", data=data,
                               headers=headers) as response:
            return response.status, await response.text()


@pytest.mark.slow
async def test_repository__anonymous_and_forged_uploads__401_and_nothing_kept(farm, connect):
    # PUT without Authorization -> 401; with a made-up credential -> 401; the blob is not there
    data = b"a stranger's blob " + str(time.time()).encode()
    url = farm.repository.base_url
    for credential in (None, f"stranger@{farm.info.endpoint.domain}:{'0' * 64}"):
        status, text = await _put(url, data, credential)
        assert status == 401 and "unauthorised" in text
    assert not farm.repository.store.has(hashlib.sha256(data).hexdigest())
    stranger = await connect()
    reply = await _ask_repository(farm, stranger)
    assert reply["performative"] == "refuse" and "not admitted" in reply["content"]
    assert "X-upload-credential" not in reply


@pytest.mark.slow
async def test_repository__admitted_agent__credential_by_acl_uploads_within_quota(farm, connect):
    # admitted: query-ref repository-query -> inform + X-upload-credential; PUT with it -> 201;
    # a blob that would pass the quota -> 507 and the store is unchanged
    agent = await connect()
    joined = await agent.request(farm.info.ams, _ams_register(str(agent.boundjid.bare)),
                                 **{"X-join-token": farm.join_token})
    assert joined["performative"] == "inform"
    reply = await _ask_repository(farm, agent)
    credential = reply["X-upload-credential"]
    assert reply["performative"] == "inform" and credential.startswith(str(agent.boundjid.bare))
    assert credential not in reply["content"]  # a parameter, so never in the trace
    url = json.loads(reply["content"])["base-url"]
    data = b"an admitted agent's tile " + str(time.time()).encode()
    assert (await _put(url, data, credential))[0] == 201
    store = farm.repository.store
    saved = store.max_total_bytes
    store.max_total_bytes = store.used_bytes + 100
    try:
        used = store.used_bytes
        status, text = await _put(url, b"x" * 1000, credential)
        assert status == 507 and "quota-exceeded" in text
        assert store.used_bytes == used and not store.has(hashlib.sha256(b"x" * 1000).hexdigest())
    finally:
        store.max_total_bytes = saved


@pytest.mark.slow
async def test_repository__unreferenced_upload__removed_by_garbage_collection(farm, connect):
    # an upload no work names is removed once older than the grace period; the tiles the
    # Blackboard's rows name are kept
    from magarro.ontology.blackboard import BbTask
    from magarro.ontology.rendering import BlobRef, Rectangle, TileResult, TileSpec

    store = farm.repository.store
    orphan = store.put_bytes(b"nobody's " + str(time.time()).encode())
    tile = store.put_bytes(b"a finished tile " + str(time.time()).encode())
    board = farm._blackboard.store
    work = f"w-gc-{time.monotonic_ns()}"
    await board.create_work(work, [BbTask(id_task="t1", size=16, complexity=1.0)])
    await board.assign(work, "t1", "render-1@localhost")
    spec = TileSpec(scene_sha256="1" * 64, image_width=4, image_height=4,
                    rect=Rectangle(x=0, y=0, width=4, height=4), spp=1, max_depth=2, seed=1,
                    variant="scalar_rgb")
    await board.write_real(work, "t1", agent="render-1@localhost", t_real=1.0, result=TileResult(
        work_id=work, task_id="t1", spec=spec, t_real=1.0,
        tile=BlobRef(url=f"{farm.repository.base_url}/blobs/{tile.sha256}", sha256=tile.sha256,
                     size=tile.size)))
    farm.repository.gc_grace = 3600.0
    await farm.repository.collect()
    assert store.has(orphan.sha256)  # young: its work-request may be on its way
    farm.repository.gc_grace = 0.0
    try:
        await farm.repository.collect()
    finally:
        farm.repository.gc_grace = 3600.0
    assert not store.has(orphan.sha256) and store.has(tile.sha256)


def test_blob_store__quota__in_flight_uploads_count_and_removal_frees(tmp_path):
    store = BlobStore(tmp_path, max_total_bytes=1000)
    first = store.writer()
    first.write(b"a" * 600)
    second = store.writer()
    with pytest.raises(BlobError) as refused:
        second.write(b"b" * 600)  # 600 in flight + 600 > 1000
    assert refused.value.fault is BlobFault.QUOTA_EXCEEDED
    kept = first.commit()
    assert store.used_bytes == 600
    store.put_bytes(b"a" * 600, expected_sha256=kept.sha256)  # stored once, counted once
    assert store.used_bytes == 600
    assert [b.sha256 for b in store.collect(set(), older_than=0.0)] == [kept.sha256]
    assert store.used_bytes == 0
    reopened = BlobStore(tmp_path, max_total_bytes=1000)
    assert reopened.used_bytes == 0
