"""The Render agent in one process with a real embedded XMPP server, real AMS, DF, Blackboard
and Model Repository agents and real Mitsuba; the Master is scripted (a plain FipaAgent of the
test)."""

from __future__ import annotations

import asyncio
import hashlib

import aiohttp
import numpy as np
import pytest
import pytest_asyncio

from magarro.agents.blackboard import BlackboardAgent
from magarro.agents.blob_store import BlobClient
from magarro.agents.render_agent import RenderAgent
from magarro.agents.repository import RepositoryAgent
from magarro.agents.scene_package import pack_scene
from magarro.ontology.agent_management import (
    DfAgentDescription, ServiceDescription, ApService,
)
from magarro.ontology.blackboard import (
    ONTOLOGY_NAME as BB, BbAssign, BbCreateWork, BbQuery, BbTask, TaskState,
)
from magarro.ontology.errors import ERROR_ONTOLOGY
from magarro.ontology.rendering import (
    SampleMap,
    ONTOLOGY_NAME as RENDERING, BlobRef, CallForBids, FailureKind, Level, OpenTask,
    ProfileReport, Rectangle, RenderTask, TaskFailed, TaskOutline, TileResult,
    WorkAnnouncement,
)
from magarro.platform.agent import FipaAgent
from magarro.platform.ams import AmsAgent
from magarro.platform.df import DfAgent
from magarro.platform.membership import search_df
from magarro.render.sample_sums import resolve, sums_from_npy
from magarro.rules.expert import Expert
from magarro.scenes import Baseline

pytestmark = pytest.mark.timeout(60)

W = H = 16
RECTS = {"t1": Rectangle(x=0, y=0, width=8, height=16), "t2": Rectangle(x=8, y=0, width=8,
                                                                       height=16)}


async def _start(agent, endpoint):
    await asyncio.wait_for(agent.start(auto_register=True), 15)
    return agent


def _directory_agents(endpoint, services):
    ams_jid, df_jid = endpoint.unique_jid("ams"), endpoint.unique_jid("df")
    df = DfAgent(df_jid, endpoint.password_for(df_jid), port=endpoint.port, trusted=(ams_jid,))
    ams = AmsAgent(ams_jid, endpoint.password_for(ams_jid), port=endpoint.port, df=df_jid,
                   platform_name="test", heartbeat_timeout=5.0,
                   services=(ApService(name="df", type="fipa-df", addresses=(df_jid,)),
                             *services))
    return ams_jid, [df, ams]


@pytest_asyncio.fixture(scope="module", loop_scope="session")
async def platform(embedded_xmpp, tmp_path_factory):
    ep, tmp = embedded_xmpp, tmp_path_factory.mktemp("render-agent")
    jids = {name: ep.unique_jid(name) for name in ("bb", "repo", "master", "render")}
    master = FipaAgent(jids["master"], ep.password_for(jids["master"]), port=ep.port)
    blackboard = BlackboardAgent(jids["bb"], ep.password_for(jids["bb"]), port=ep.port,
                                 db_path=tmp / "bb.sqlite", masters=(jids["master"],))
    repository = RepositoryAgent(jids["repo"], ep.password_for(jids["repo"]), port=ep.port,
                                 root=tmp / "blobs")
    services = (ApService(name="blackboard", type="blackboard", addresses=(jids["bb"],)),
                ApService(name="repository", type="repository", addresses=(jids["repo"],)),
                ApService(name="master", type="master", addresses=(jids["master"],)))
    ams, directory = _directory_agents(ep, services)
    started = []
    for agent in (*directory, blackboard, repository, master):
        started.append(await _start(agent, ep))
    expert = await asyncio.to_thread(Expert.from_file)
    render = RenderAgent(jids["render"], ep.password_for(jids["render"]), port=ep.port, ams=ams,
                         vcp=1.0, expert=expert, work_dir=tmp / "work", lease=4.0)
    started.append(await _start(render, ep))
    await asyncio.wait_for(asyncio.shield(render.joined), 15)
    session = aiohttp.ClientSession()
    client = BlobClient(session)
    scene = await client.upload(repository.base_url, pack_scene(
        "cornell", width=W, height=H, baseline=Baseline(spp=2, max_depth=8)))
    yield {"master": master, "render": render, "bb": jids["bb"], "scene": scene,
           "blobs": client, "repo_url": repository.base_url, "directory": directory,
           "blob_root": tmp / "blobs", "df": directory[0].address}
    await session.close()
    for agent in reversed(started):
        await agent.stop()


def _announcement(work_id, scene, *, spp=2, profile=("t1", "t2")):
    return WorkAnnouncement(
        work_id=work_id, scene=scene, image_width=W, image_height=H,
                                                                                       baseline=Baseline(spp=spp, max_depth=8), optimisation=Level.VS, profile=profile,
        tasks=tuple(TaskOutline(task_id=t, rect=r, complexity=0.3 + 0.4 * (t == "t2"),
                                neighbour_difference=0.5) for t, r in RECTS.items()))


def _render_task(work_id, task_id, scene, *, spp=2, extra=None):
    return RenderTask(work_id=work_id, task_id=task_id, scene=scene, image_width=W,
                      image_height=H, rect=RECTS[task_id], complexity=0.7,
                      neighbour_difference=0.5, baseline=Baseline(spp=spp, max_depth=8),
                      optimisation=Level.VS, seed=11, **(extra or {}))


async def _create_work(p, work_id):
    outcome = await p["master"].request(p["bb"], BbCreateWork(id_work=work_id, tasks=tuple(
        BbTask(id_task=t, size=r.size, complexity=0.5) for t, r in RECTS.items())),
        ontology=BB)
    assert outcome.ok, outcome


async def _announce(p, work_id, **kwargs):
    await _create_work(p, work_id)
    return await p["master"].request(p["render"].address, _announcement(
        work_id, p["scene"], **kwargs), ontology=RENDERING, timeout=30)


async def _auction(p, work_id, task_id, *, spp=2, extra=None):
    """cfp -> propose -> accept(render-task) -> inform; the task assigned on the Blackboard."""
    master, render = p["master"], p["render"]

    async def evaluate(proposals):
        await master.request(p["bb"], BbAssign(id_work=work_id, id_task=task_id,
                                               agent=render.address), ontology=BB)
        return {q.sender: _render_task(work_id, task_id, p["scene"], spp=spp, extra=extra)
                for q in proposals}

    cfp = CallForBids(work_id=work_id, tasks=tuple(
        OpenTask(task_id=t, complexity=0.3 + 0.4 * (t == "t2")) for t in RECTS))
    return await master.contract_net([render.address], cfp, ontology=RENDERING,
                                     evaluate=evaluate, deadline=5, result_timeout=30)


async def test_render_agent__joins_platform__render_service_at_df_outlives_lease(platform):
    # AMS get-description, register; DF register (lease 4 s), heartbeats and DF modify renew it
    render = platform["render"]
    assert render.membership.platform.address_of("blackboard") == platform["bb"]
    await asyncio.sleep(5.0)  # longer than the lease and than the AMS's heartbeat timeout
    found = await search_df(platform["master"], platform["df"], DfAgentDescription(
        services=(ServiceDescription(type="render"),)))
    assert [entry.name for entry in found] == [render.address]
    service = found[0].services[0]
    assert set(service.protocols) == {"fipa-contract-net", "fipa-request"}
    assert service.ontologies == ("magarro-rendering",)


async def test_render_agent__announce_auction_render__tile_in_repository(platform):
    # request(work-announcement) -> agree, inform(profile-report);
    # cfp -> propose(bid t2, t1) -> accept(render-task t1) -> inform(tile-result)
    outcome = await _announce(platform, "w-flow")
    assert outcome.ok and outcome.agreed, outcome
    report = outcome.content
    assert isinstance(report, ProfileReport) and {c.task_id for c in report.costs} == set(RECTS)
    assert all(c.cost > 0 and c.profile_spp == 1 for c in report.costs)
    rows = (await platform["master"].query(platform["bb"], BbQuery(id_work="w-flow"),
                                           ontology=BB)).content.rows
    assert all(row.t_est is not None for row in rows)

    result = await _auction(platform, "w-flow", "t1")
    proposal = result.proposals[platform["render"].address].content
    assert [c.task_id for c in proposal.choices] == ["t2", "t1"]   # most complex first
    tile = result.results[platform["render"].address].content
    assert isinstance(tile, TileResult) and tile.task_id == "t1" and tile.nonfinite_pixels == 0
    assert tile.rl is not None and tile.t_real > 0 and tile.t_est is not None
    region = tile.sums_region
    sums = sums_from_npy(await platform["blobs"].fetch(tile.tile),
                         shape=(region.height, region.width))
    pixels = resolve(sums)
    assert np.isfinite(sums).all() and pixels.mean() > 0
    # the sums cover the task (and its filter's reach): every pixel of the task has weight
    inner = sums[tile.spec.rect.y - region.y:, tile.spec.rect.x - region.x:][
        :tile.spec.rect.height, :tile.spec.rect.width, 3]
    assert (inner > 0).all()
    # the pilot's sums are in the Repository, and cover the profiled tasks
    pilot = sums_from_npy(await platform["blobs"].fetch(report.pilot),
                          shape=(report.pilot_region.height, report.pilot_region.width))
    assert report.pilot_spp == 1 and (pilot[..., 3] > 0).mean() > 0.9
    assert tile.spec.scene_sha256 == platform["scene"].sha256 and tile.spec.seed == 11
    row = (await platform["master"].query(platform["bb"], BbQuery(id_work="w-flow",
                                                                  id_task="t1"),
                                          ontology=BB)).content.rows[0]
    # T_real goes one way, in the tile result: the Master journals it once it accepts the tile
    # (agents/work_progress.py), so the agent itself leaves the row assigned
    assert row.state == TaskState.ASSIGNED and row.t_real is None


async def test_render_agent__task_with_sample_map_and_pass__rendered_as_asked(platform):
    # rules samples: accept(render-task spp 6, a map of 2 blocks: 4 and 8 samples a pixel,
    # pass 2) -> inform(tile-result): the map's samples, the density spp x weight, the pass
    outcome = await _announce(platform, "w-map")
    assert outcome.ok, outcome
    sample_map = SampleMap(block=8, rows=2, columns=1, counts=(4, 8))
    result = await _auction(platform, "w-map", "t1", extra=dict(
        spp=6, sample_map=sample_map, pass_index=2, sample_weight=0.5))
    tile = result.results[platform["render"].address].content
    assert isinstance(tile, TileResult), tile
    assert tile.spec.sample_map == sample_map and tile.pass_index == 2
    assert tile.samples == 8 * 8 * (4 + 8) and tile.density == pytest.approx(3.0)
    region = tile.sums_region
    sums = sums_from_npy(await platform["blobs"].fetch(tile.tile),
                         shape=(region.height, region.width))
    assert np.isfinite(sums).all() and resolve(sums).mean() > 0


async def test_render_agent__cfp_while_rendering__refused(platform):
    # accept(render-task, 8192 spp) ... cfp -> refuse(busy) ... inform(tile-result)
    await _announce(platform, "w-busy", profile=())
    rendering = asyncio.ensure_future(_auction(platform, "w-busy", "t2", spp=8192))
    for _ in range(400):
        if platform["render"].rendering is not None:
            break
        await asyncio.sleep(0.01)
    assert platform["render"].rendering == ("w-busy", "t2")
    second = await platform["master"].contract_net(
        [platform["render"].address], CallForBids(work_id="w-busy", tasks=(
            OpenTask(task_id="t1", complexity=0.5),)), ontology=RENDERING,
        evaluate=lambda proposals: (), deadline=5)
    assert second.refused == (platform["render"].address,)
    first = await rendering
    assert platform["render"].address in first.results


async def test_render_agent__cfp_for_unknown_work__refused(platform):
    # cfp(work never announced) -> refuse(scene not loaded)
    outcome = await platform["master"].contract_net(
        [platform["render"].address], CallForBids(work_id="w-unknown", tasks=(
            OpenTask(task_id="t1", complexity=0.5),)), ontology=RENDERING,
        evaluate=lambda proposals: (), deadline=5)
    assert outcome.refused == (platform["render"].address,)


@pytest.mark.parametrize("broken, kind", [("digest", FailureKind.DIGEST_MISMATCH),
                                          ("not-a-scene", FailureKind.SCENE_UNAVAILABLE)])
async def test_render_agent__broken_scene_blob__failure_with_kind(platform, broken, kind):
    # request(work-announcement, broken blob) -> agree, failure(kind: ...)
    garbage = await platform["blobs"].upload(platform["repo_url"], b"not a tar archive")
    if broken == "digest":
        scene = BlobRef(url=garbage.url, sha256=hashlib.sha256(b"other").hexdigest(),
                        size=garbage.size)
    else:
        scene = garbage
    await _create_work(platform, f"w-{broken}")
    outcome = await platform["master"].request(
        platform["render"].address, _announcement(f"w-{broken}", scene), ontology=RENDERING,
        timeout=20)
    assert outcome.kind == "failed" and outcome.agreed
    assert outcome.message.ontology == ERROR_ONTOLOGY
    assert outcome.reason.startswith(kind.value), outcome.reason


class _NanScene:
    """A loaded scene whose renders are NaN (a broken tile), to check nothing NaN is shipped."""

    width, height, variant, digest = W, H, "llvm_ad_rgb", "0" * 64

    class baseline:  # noqa: N801 (shaped like magarro.scenes.Baseline)
        rr_depth = 5

    def render_sums(self, rects, *, spp, max_depth, seed, rr_depth, weight=1.0):
        from magarro.render.sample_sums import CHANNELS, SampleSums

        r = rects[0]
        return SampleSums(region=r, data=np.full((r.height, r.width, CHANNELS), np.nan, dtype=np.float32),
                          width=W, height=H, spp=spp)


async def test_render_agent__nan_tile__failure_nonfinite_not_shipped(platform):
    # accept(render-task) -> failure(task-failed nonfinite-pixels), no blob stored
    render = platform["render"]
    fake = BlobRef(url=f"{platform['repo_url']}/blobs/{'e' * 64}", sha256="e" * 64, size=1)
    render.scenes.put(fake.sha256, _NanScene())
    task = _render_task("w-nan", "t1", fake)
    blobs_before = sorted(platform["blob_root"].rglob("*"))
    reply = await render._on_accept(type("In", (), {"content": task})())
    assert isinstance(reply.content, TaskFailed)
    assert reply.content.kind is FailureKind.NONFINITE_PIXELS
    assert reply.content.spec.rect == RECTS["t1"] and "NaN or Inf" in reply.content.detail
    assert sorted(platform["blob_root"].rglob("*")) == blobs_before
    assert render.rendering is None
    render.scenes.drop(fake.sha256)


async def test_render_agent__prepare_scene__loaded_and_kernel_built_before_the_work(platform):
    # request(prepare-scene) -> agree, inform(prepare-scene); the scene is then loaded, and the
    # work's pilot builds no kernel of its own. How many the prepare compiles is not this
    # test's to fix: a kernel bakes in the drjit registry ids of the scene's objects (a scene
    # loaded while another lives gets new ids, so new kernels) and drjit's disk cache, shared by
    # every process on the machine, serves one compiled before; so 0, 1 or 2 (its uniform and
    # sample-map kernels; `built <= 1` failed in the suite when the reloaded scene's ids moved)
    from magarro.ontology.rendering import PrepareScene
    render = platform["render"]
    render.scenes.clear()
    prepare = PrepareScene(work_id="w-prep", scene=platform["scene"], max_depth=8)
    outcome = await platform["master"].request(render.address, prepare, ontology=RENDERING,
                                               timeout=30)
    assert outcome.ok and outcome.agreed and outcome.content == prepare
    assert render.scenes.loaded(platform["scene"].sha256) is not None
    built = render.kernels.get(platform["scene"].sha256, 0)
    assert built <= 2      # the two kernels of the depth, never a third (one-lane) one
    report = (await _announce(platform, "w-prep")).content
    # the prepare's kernels are reported with the pilot; the pilot built none of its own
    # (on an empty disk cache it can build one: the first render of a new scene on a worker
    # thread that rendered another compiles a uniform-kernel variant, docs/measured-facts.md;
    # the agent's Mitsuba work on one thread would close it)
    assert isinstance(report, ProfileReport) and report.kernels == built
    assert render.kernels.get(platform["scene"].sha256, 0) == 0   # reported once


async def test_render_agent__prepare_scene_with_a_pilot_share__its_stripes_summed(platform):
    # request(prepare-scene, pilot share 1 of 2) -> inform(profile-report): the sums of its
    # stripes (rows 8-15 of 16 here) over their bounding box, the render seconds, no costs
    from magarro.agents.pilot_plan import pilot_stripes
    from magarro.ontology.rendering import PrepareScene
    from magarro.render.sample_sums import sums_from_npy

    render = platform["render"]
    prepare = PrepareScene(work_id="w-stripes", scene=platform["scene"], max_depth=8,
                           pilot_index=1, pilot_parts=2, pilot_spp=2)
    outcome = await platform["master"].request(render.address, prepare, ontology=RENDERING,
                                               timeout=60)
    report = outcome.content
    assert outcome.ok and isinstance(report, ProfileReport), outcome
    assert report.costs == () and report.pilot_spp == 2 and report.pilot_seconds > 0
    region = report.pilot_region
    sums = sums_from_npy(await platform["blobs"].fetch(report.pilot),
                         shape=(region.height, region.width))
    weight = np.zeros((16, 16))
    weight[region.y:region.y + region.height, region.x:region.x + region.width] = sums[..., 3]
    for stripe in pilot_stripes(1, 2, 16, 16):
        assert (weight[stripe.y:stripe.y + stripe.height] > 0).all()
    assert (weight[:4] == 0).all()     # share 0's rows, beyond the filter's reach: not here


async def test_render_agent__pilot_continuation__same_stripes_other_samples(platform):
    # prepare-scene pass 0 then pass 1 (the continuation), the same share and samples: the same
    # stripes and density (filter weights by pixel vary with the sample positions), but other
    # samples (its own seed): the sums differ
    from magarro.ontology.rendering import PrepareScene
    from magarro.render.sample_sums import sums_from_npy

    passes = []
    for pilot_pass in (0, 1):
        prepare = PrepareScene(work_id="w-more", scene=platform["scene"], max_depth=8,
                               pilot_index=0, pilot_parts=2, pilot_spp=2, pilot_pass=pilot_pass)
        outcome = await platform["master"].request(platform["render"].address, prepare,
                                                   ontology=RENDERING, timeout=60)
        report = outcome.content
        assert outcome.ok and isinstance(report, ProfileReport) and report.pilot_spp == 2
        passes.append((report.pilot_region, sums_from_npy(
            await platform["blobs"].fetch(report.pilot),
            shape=(report.pilot_region.height, report.pilot_region.width))))
    (region0, first), (region1, second) = passes
    assert region0 == region1
    assert ((first[..., 3] > 0) == (second[..., 3] > 0)).all() and (first[..., 3] > 0).any()
    assert second[..., 3].sum() == pytest.approx(first[..., 3].sum(), rel=0.05)
    assert not np.allclose(first[..., 0:3], second[..., 0:3])


async def test_render_agent__prepare_scene_of_missing_blob__failure_names_it(platform):
    # request(prepare-scene, a blob the Repository lacks) -> agree, failure(scene-unavailable)
    from magarro.ontology.rendering import PrepareScene

    missing = BlobRef(url=f"{platform['repo_url']}/blobs/{'f' * 64}", sha256="f" * 64, size=10)
    outcome = await platform["master"].request(
        platform["render"].address, PrepareScene(work_id="w-miss", scene=missing),
        ontology=RENDERING, timeout=30)
    assert not outcome.ok and "scene-unavailable" in (outcome.reason or str(outcome.content))
