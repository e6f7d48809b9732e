"""The scene cache the Analyst and the render agents share: real packages served by a real blob
server on loopback, fetched, checked, unpacked into the cache folder and loaded by Mitsuba."""

from __future__ import annotations

import asyncio
import hashlib

import aiohttp
import msgspec
import pytest

from magarro.agents.blob_store import BlobClient, BlobServer, BlobStore
from magarro.agents.scene_cache import SceneCache, SceneUnavailable
from magarro.agents.scene_package import UNPACKED, pack_scene
from magarro.ontology.rendering import FailureKind
from magarro.scenes import Baseline

XML = """<scene version="3.0.0">
  <integrator type="path"><integer name="max_depth" value="3"/></integrator>
  <sensor type="perspective"><film type="hdrfilm"><integer name="width" value="8"/>
  <integer name="height" value="6"/></film><sampler type="independent">
  <integer name="sample_count" value="2"/></sampler></sensor>
  <emitter type="constant"/></scene>"""


@pytest.fixture
async def served(tmp_path):
    """(upload, cache factory, fetch count): a blob server and a client that counts GETs."""
    gets = []

    async def on_request(session, context, params):
        gets.append(str(params.url))

    trace = aiohttp.TraceConfig()
    trace.on_request_start.append(on_request)
    async with BlobServer(BlobStore(tmp_path / "blobs")) as server, \
            aiohttp.ClientSession(trace_configs=[trace]) as session:
        blobs = BlobClient(session)

        async def upload(data: bytes):
            ref = await blobs.upload(server.base_url, data)
            gets.clear()
            return ref

        def cache(**kwargs):
            return SceneCache(blobs, mitsuba=asyncio.Lock(), cache_dir=tmp_path / "cache",
                              **kwargs)

        yield upload, cache, gets


def _xml_package(tmp_path, name="scene.xml", text=XML):
    folder = tmp_path / "user"
    folder.mkdir(exist_ok=True)
    (folder / name).write_text(text)
    return pack_scene(folder / name)


async def test_scene_cache__xml_package__unpacked_under_its_digest_loaded_once(served, tmp_path):
    # fetch (digest checked) -> unpack into cache/scenes/<sha256> -> load; asked again: no fetch
    upload, cache, gets = served
    ref = await upload(_xml_package(tmp_path))
    scenes = cache()
    first, second = await asyncio.gather(scenes.scene(ref), scenes.scene(ref))
    assert first is second and (first.width, first.height) == (8, 6)
    assert len(gets) == 1                      # two concurrent asks, one fetch and one load
    folder = tmp_path / "cache" / "scenes" / ref.sha256
    assert (folder / UNPACKED).read_text() == ref.sha256
    assert await scenes.scene(ref) is first and len(gets) == 1
    assert scenes.loaded(ref.sha256) is first and scenes.latest() is first


async def test_scene_cache__bytes_not_the_ones_named__digest_mismatch_nothing_loaded(
        served, tmp_path):
    # a blob-ref naming another digest for the served bytes: refused before any unpacking
    upload, cache, _ = served
    ref = await upload(_xml_package(tmp_path))
    other = hashlib.sha256(b"another scene").hexdigest()
    forged = msgspec.structs.replace(ref, sha256=other)
    scenes = cache()
    with pytest.raises(SceneUnavailable) as error:
        await scenes.scene(forged)
    assert error.value.kind is FailureKind.DIGEST_MISMATCH
    assert "not " + other in error.value.detail
    assert len(scenes) == 0 and not (tmp_path / "cache" / "scenes" / other).exists()


async def test_scene_cache__blob_that_is_not_a_package__refused_scene_unavailable(served):
    upload, cache, _ = served
    ref = await upload(b"these bytes are no tar archive" * 10)
    with pytest.raises(SceneUnavailable) as error:
        await cache().scene(ref)
    assert error.value.kind is FailureKind.SCENE_UNAVAILABLE
    assert "not a loadable scene" in error.value.detail and "not a scene package" in \
        error.value.detail


async def test_scene_cache__package_mitsuba_refuses__refused_with_mitsubas_reason(
        served, tmp_path):
    # a well-formed package whose XML names a plugin Mitsuba does not have
    upload, cache, _ = served
    ref = await upload(_xml_package(tmp_path, text=XML.replace('type="path"',
                                                               'type="no-such-integrator"')))
    with pytest.raises(SceneUnavailable) as error:
        await cache().scene(ref)
    assert error.value.kind is FailureKind.SCENE_UNAVAILABLE
    assert "no-such-integrator" in error.value.detail


async def test_scene_cache__blob_missing__scene_unavailable_names_the_answer(served, tmp_path):
    upload, cache, _ = served
    ref = await upload(_xml_package(tmp_path))
    missing = msgspec.structs.replace(ref, url=ref.url.replace(ref.sha256, "f" * 64),
                                      sha256="f" * 64)
    with pytest.raises(SceneUnavailable) as error:
        await cache().scene(missing)
    assert error.value.kind is FailureKind.SCENE_UNAVAILABLE and "404" in error.value.detail


async def test_scene_cache__keep_one__least_recently_used_dropped_then_loaded_again(
        served, tmp_path):
    upload, cache, gets = served
    a = await upload(_xml_package(tmp_path, "a.xml"))
    b = await upload(pack_scene("cornell", width=8, height=8,
                                baseline=Baseline(spp=1, max_depth=2)))
    scenes = cache(keep=1)
    await scenes.scene(a)
    await scenes.scene(b)
    assert scenes.loaded(a.sha256) is None and scenes.loaded(b.sha256) is not None
    assert (await scenes.scene(a)).width == 8 and len(gets) == 3


def test_scene_cache__keep_zero__refused():
    with pytest.raises(ValueError, match="at least one"):
        SceneCache(None, mitsuba=asyncio.Lock(), keep=0)
