"""Model Repository core: content-addressed blobs, atomic writes, and real HTTP on loopback."""

import hashlib
import socket

import aiohttp
import pytest

from magarro.agents.blob_store import (
    BlobClient, BlobError, BlobFault, BlobServer, BlobStore,
)
from magarro.ontology.rendering import RENDERING, BlobRef

DATA = b"scene bytes " * 1000
SHA = hashlib.sha256(DATA).hexdigest()

def _leftovers(store: BlobStore) -> list:
    return list((store.root / ".tmp").iterdir())

def test_store__put_bytes__read_back_under_digest(tmp_path):
    store = BlobStore(tmp_path)
    blob = store.put_bytes(DATA)
    assert (blob.sha256, blob.size) == (SHA, len(DATA))
    assert store.path(SHA) == tmp_path / SHA[:2] / SHA
    assert store.read_bytes(SHA) == DATA and store.verify(SHA)
    assert _leftovers(store) == []

def test_store__same_blob_twice__idempotent(tmp_path):
    store = BlobStore(tmp_path)
    assert store.put_bytes(DATA) == store.put_bytes(DATA, expected_sha256=SHA)
    assert _leftovers(store) == []

def test_store__expected_digest_differs__refused_nothing_written(tmp_path):
    store = BlobStore(tmp_path)
    with pytest.raises(BlobError) as error:
        store.put_bytes(DATA, expected_sha256="0" * 64)
    assert error.value.fault is BlobFault.DIGEST_MISMATCH
    assert not store.has(SHA) and not store.has("0" * 64) and _leftovers(store) == []

def test_store__over_size_limit__refused_nothing_written(tmp_path):
    store = BlobStore(tmp_path, max_blob_bytes=100)
    with pytest.raises(BlobError) as error:
        store.put_chunks([b"x" * 60, b"x" * 60])
    assert error.value.fault is BlobFault.TOO_LARGE and _leftovers(store) == []

def test_store__writer_mid_write__blob_not_visible_until_commit(tmp_path):
    store = BlobStore(tmp_path)
    writer = store.writer(SHA)
    writer.write(DATA[:100])
    assert not store.has(SHA)
    writer.write(DATA[100:])
    writer.commit()
    assert store.has(SHA)

def test_store__crash_left_temp_file__removed_at_next_start(tmp_path):
    store = BlobStore(tmp_path)
    store.writer().write(b"half a blob")  # never committed: the process "crashed"
    assert len(_leftovers(store)) == 1
    assert _leftovers(BlobStore(tmp_path)) == []

@pytest.mark.parametrize("name", ["../../etc/passwd", "A" * 64, "abc", "", SHA + "0"])
def test_store__malformed_digest__bad_digest_error(tmp_path, name):
    with pytest.raises(BlobError) as error:
        BlobStore(tmp_path).path(name)
    assert error.value.fault is BlobFault.BAD_DIGEST

def test_store__missing_blob__not_found(tmp_path):
    with pytest.raises(BlobError) as error:
        BlobStore(tmp_path).read_bytes(SHA)
    assert error.value.fault is BlobFault.NOT_FOUND

@pytest.fixture
async def served(tmp_path):
    store = BlobStore(tmp_path / "repo", max_blob_bytes=64 * 1024)
    async with BlobServer(store) as server, aiohttp.ClientSession() as session:
        yield store, server, BlobClient(session), session

async def test_http__upload_then_fetch__same_bytes_checked(served):
    store, server, client, _ = served
    assert server.base_url.startswith("http://127.0.0.1:")
    ref = await client.upload(server.base_url, DATA)
    assert ref == BlobRef(url=f"{server.base_url}/blobs/{SHA}", sha256=SHA, size=len(DATA))
    assert store.read_bytes(SHA) == DATA
    assert await client.fetch(ref) == DATA

async def test_http__upload_twice__same_ref(served):
    _, server, client, _ = served
    assert await client.upload(server.base_url, DATA) == await client.upload(server.base_url,
                                                                              DATA)

async def test_http__post__server_names_the_blob(served):
    _, server, _, session = served
    async with session.post(f"{server.base_url}/blobs", data=b"tile") as response:
        assert response.status == 201
        ref = RENDERING.decode(await response.text())
    assert ref.sha256 == hashlib.sha256(b"tile").hexdigest() and ref.size == 4

async def test_http__put_body_not_matching_name__400_nothing_stored(served):
    store, server, _, session = served
    async with session.put(f"{server.base_url}/blobs/{'0' * 64}", data=DATA) as response:
        assert response.status == 400
        assert "digest-mismatch" in await response.text()
    assert not store.has(SHA) and _leftovers(store) == []

async def test_http__put_over_limit_with_length__413(served):
    store, server, client, _ = served
    with pytest.raises(BlobError) as error:
        await client.upload(server.base_url, b"x" * (64 * 1024 + 1))
    assert error.value.fault is BlobFault.TOO_LARGE  # refused by the client before sending
    client.max_blob_bytes = 1 << 20
    with pytest.raises(BlobError) as error:
        await client.upload(server.base_url, b"x" * (64 * 1024 + 1))
    assert error.value.fault is BlobFault.TOO_LARGE  # refused by the server: 413
    assert _leftovers(store) == []

async def test_http__put_over_limit_chunked_no_length__413_nothing_left(served):
    store, server, _, session = served

    async def body():
        for _ in range(40):
            yield b"y" * 4096

    async with session.post(f"{server.base_url}/blobs", data=body()) as response:
        assert response.status == 413
    assert _leftovers(store) == []

async def test_http__unknown_blob__not_found(served):
    _, server, client, _ = served
    with pytest.raises(BlobError) as error:
        await client.fetch(BlobRef(url=f"{server.base_url}/blobs/{SHA}", sha256=SHA, size=3))
    assert error.value.fault is BlobFault.NOT_FOUND

async def test_http__malformed_name__400(served):
    _, server, _, session = served
    async with session.get(f"{server.base_url}/blobs/not-a-digest") as response:
        assert response.status == 400

async def test_http__blob_corrupted_on_server__client_detects_digest_mismatch(served):
    store, server, client, _ = served
    ref = await client.upload(server.base_url, DATA)
    store.path(SHA).write_bytes(b"X" + DATA[1:])  # bit rot or tampering, same size
    with pytest.raises(BlobError) as error:
        await client.fetch(ref)
    assert error.value.fault is BlobFault.DIGEST_MISMATCH

async def test_http__ref_names_wrong_size__client_detects_size_mismatch(served):
    _, server, client, _ = served
    ref = await client.upload(server.base_url, DATA)
    for size in (len(DATA) - 1, len(DATA) + 1):
        with pytest.raises(BlobError) as error:
            await client.fetch(BlobRef(url=ref.url, sha256=SHA, size=size))
        assert error.value.fault is BlobFault.SIZE_MISMATCH

async def test_http__fetch_into_local_store__stored_and_verified(served, tmp_path):
    _, server, client, _ = served
    ref = await client.upload(server.base_url, DATA)
    local = BlobStore(tmp_path / "cache")
    blob = await client.fetch_into(ref, local)
    assert blob.sha256 == SHA and local.read_bytes(SHA) == DATA

async def test_http__server_gone__unavailable(tmp_path):
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    async with aiohttp.ClientSession() as session:
        with pytest.raises(BlobError) as error:
            await BlobClient(session).fetch(
                BlobRef(url=f"http://127.0.0.1:{port}/blobs/{SHA}", sha256=SHA, size=1))
    assert error.value.fault is BlobFault.UNAVAILABLE
