"""A render agent's capabilities at the DF (real embedded XMPP server, AMS, DF), and the
Master's filter reading the farm's failure record (no SPADE run needed)."""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest
import pytest_asyncio

from magarro.agents.eligibility import advertised
from magarro.agents.master import MasterAgent, Services, _Run
from magarro.agents.render_agent import RenderAgent
from magarro.agents.work_progress import WorkProgress
from magarro.ontology.agent_management import (
    ONTOLOGY_NAME as AGENT_MANAGEMENT, ApService, DfAgentDescription, DfNotification,
    NotificationEvent, Property, Search, ServiceDescription,
)
from magarro.ontology.rendering import Analysis, BlobRef, Capabilities, Requirement, WorkRequest
from magarro.platform.agent import FipaAgent
from magarro.platform.ams import AmsAgent
from magarro.platform.df import DfAgent
from magarro.platform.membership import search_df
from magarro.ontology.baseline import Baseline

pytestmark = pytest.mark.timeout(60)

RENDER = DfAgentDescription(services=(ServiceDescription(type="render"),))


@pytest_asyncio.fixture
async def directory(embedded_xmpp):
    ep = embedded_xmpp
    ams_jid, df_jid, peer_jid = (ep.unique_jid(n) for n in ("ams", "df", "peer"))
    df = DfAgent(df_jid, ep.password_for(df_jid), port=ep.port, trusted=(ams_jid,))
    ams = AmsAgent(ams_jid, ep.password_for(ams_jid), port=ep.port, df=df_jid,
                   platform_name="test", heartbeat_timeout=5.0,
                   services=(ApService(name="df", type="fipa-df", addresses=(df_jid,)),))
    peer = FipaAgent(peer_jid, ep.password_for(peer_jid), port=ep.port)
    agents = [df, ams, peer]
    for agent in agents:
        await asyncio.wait_for(agent.start(auto_register=True), 15)
    yield {"ams": ams_jid, "df": df_jid, "peer": peer, "endpoint": ep}
    for agent in reversed(agents):
        await agent.stop()


async def test_render_agent__capabilities_at_df__advertise_changes_them_subscribers_told(
        directory, tmp_path):
    # agent joins with {llvm, 2 cores, gpu} -> DF search shows them; advertise(+big-mem) ->
    # DF modify -> a subscriber for tag big-mem is told, the search shows the new entry
    ep, peer = directory["endpoint"], directory["peer"]
    jid = ep.unique_jid("render")
    first = Capabilities(variant="llvm_ad_rgb", cores=2, memory_gib=7.5, tags=("gpu",))
    agent = RenderAgent(jid, ep.password_for(jid), port=ep.port, ams=directory["ams"], vcp=1.0,
                        expert=None, work_dir=tmp_path, lease=30.0, capabilities=first)
    await asyncio.wait_for(agent.start(auto_register=True), 15)
    try:
        await asyncio.wait_for(asyncio.shield(agent.joined), 15)
        found = advertised(await search_df(peer, directory["df"], RENDER))
        assert found[agent.address] == first

        told: asyncio.Queue = asyncio.Queue()
        wanted = DfAgentDescription(services=(ServiceDescription(
            type="render", properties=(Property(name="tag", value="big-mem"),)),))
        handle = await peer.subscribe(directory["df"], Search(description=wanted),
                                      ontology=AGENT_MANAGEMENT,
                                      on_inform=lambda i: told.put_nowait(i.content))
        second = Capabilities(variant="llvm_ad_rgb", cores=2, memory_gib=7.5,
                              tags=("gpu", "big-mem"))
        await agent.advertise(second)
        note = await asyncio.wait_for(told.get(), 5)
        assert isinstance(note, DfNotification) and note.event is NotificationEvent.MODIFIED
        assert advertised((note.description,))[agent.address] == second
        assert advertised(await search_df(peer, directory["df"], RENDER))[agent.address] == second
        assert agent.membership.entry.services[0].properties == agent.service.properties
        await handle.cancel()
    finally:
        await agent.stop()


def _master(tmp_path: Path) -> MasterAgent:
    return MasterAgent("master@localhost", "x", services=Services(
        df="df@localhost", analyst="an@localhost", blackboard="bb@localhost",
        repository_url="http://127.0.0.1:1/"), blobs=None, state_dir=tmp_path)


def _run(requires=None) -> _Run:
    scene = BlobRef(url="http://127.0.0.1:1/b", sha256="0" * 64, size=1)
    work = WorkRequest(work_id="w1", scene=scene, requires=requires)
    analysis = Analysis(work_id="w1", image_width=8, image_height=8,
                        baseline=Baseline(spp=4, max_depth=4), tasks=())
    return _Run(work, analysis, WorkProgress({}))


def test_master_filter__agent_failed_three_tasks_of_the_work__not_offered_it_again(tmp_path):
    # a fails 3 tasks of w1 -> the Master's filter leaves a out of w1, states why when alone
    gpu = Capabilities(variant="llvm_ad_rgb", cores=1, memory_gib=1.0, tags=("gpu",))
    master, run = _master(tmp_path), _run(Requirement(tags=("gpu",)))
    master.capabilities = agents = {"a@localhost": gpu, "b@localhost": gpu}  # the DF's
    assert master._offered(run, agents) == ["a@localhost", "b@localhost"]
    for _ in range(3):
        master.failures.task_failed("a@localhost", "w1")
    master.failures.save()
    assert master._offered(run, agents) == ["b@localhost"]
    assert master._excluded(run) == {"a@localhost"}
    assert master._offered(run, ["a@localhost"]) == []
    assert run.waiting_for == "a failed 3 tasks of this work"
    again = _master(tmp_path)            # a restarted Master reads the same record
    again.capabilities = agents
    assert again._offered(run, agents) == ["b@localhost"]


def test_master_filter__agent_cut_off_from_two_works__isolated_from_a_third(tmp_path):
    # a fails 3 tasks of w0 and 3 of w9 -> isolated: the Master offers w1 to b only, and
    # alone, a's isolation and its end are the waiting line
    gpu = Capabilities(variant="llvm_ad_rgb", cores=1, memory_gib=1.0, tags=("gpu",))
    master, run = _master(tmp_path), _run()
    master.capabilities = {"a@localhost": gpu, "b@localhost": None}
    for work in ("w0", "w9"):
        for _ in range(3):
            master.failures.task_failed("a@localhost", work)
    assert master._offered(run, ["a@localhost", "b@localhost"]) == ["b@localhost"]
    assert master._excluded(run) == {"a@localhost"}
    assert master._offered(run, ["a@localhost"]) == []
    assert run.waiting_for.startswith("a isolated until ")
