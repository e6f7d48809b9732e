"""One platform per module for the Master's in-process tests: the embedded XMPP server, real AMS,
DF, Blackboard (SQLite), Model Repository (HTTP on loopback) and Master; the Analyst and the
render agents are scripted (`scripted_agents`). Each test starts its own render agents and
leaves the DF when done, so the next test's Master sees only its own."""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import json

import aiohttp
import pytest
import pytest_asyncio

from magarro.agents import master as master_module
from magarro.agents.blackboard import BlackboardAgent
from magarro.agents.blob_store import BlobClient
from magarro.agents.master import MasterAgent, Services
from magarro.agents.repository import RepositoryAgent
from magarro.ontology.agent_management import ApService
from magarro.ontology.blackboard import ONTOLOGY_NAME as BLACKBOARD, BbQuery
from magarro.ontology.rendering import ONTOLOGY_NAME as RENDERING, WorkRequest
from magarro.platform.agent import FipaAgent
from magarro.platform.ams import AmsAgent
from magarro.platform.df import DfAgent
from tests.master.scripted_agents import ScriptedAnalyst, ScriptedRenderAgent, outlines

WIDTH, HEIGHT = 16, 8
COMPLEXITY = (0.2, 0.8, 0.5, 0.6)     # t1, t3, t2, t0 from the most complex down
TASKS = outlines(WIDTH, HEIGHT, COMPLEXITY)


async def _start(agent):
    await asyncio.wait_for(agent.start(auto_register=True), 15)
    return agent


@pytest_asyncio.fixture(scope="module", loop_scope="session")
async def farm(embedded_xmpp, tmp_path_factory):
    ep, tmp = embedded_xmpp, tmp_path_factory.mktemp("master")
    from magarro.render.variant import select_variant
    await asyncio.to_thread(select_variant)    # the Master writes the image as EXR with Mitsuba
    jid = {n: ep.unique_jid(n) for n in ("ams", "df", "bb", "repo", "analyst", "master", "user")}
    pw = ep.password_for
    repository = RepositoryAgent(jid["repo"], pw(jid["repo"]), port=ep.port, root=tmp / "blobs")
    df = DfAgent(jid["df"], pw(jid["df"]), port=ep.port, trusted=(jid["ams"],))
    ams = AmsAgent(jid["ams"], pw(jid["ams"]), port=ep.port, df=jid["df"], platform_name="test",
                   heartbeat_timeout=30.0, services=(
                       ApService(name="df", type="fipa-df", addresses=(jid["df"],)),
                       ApService(name="blackboard", type="blackboard", addresses=(jid["bb"],)),
                       ApService(name="repository", type="repository", addresses=(jid["repo"],)),
                       ApService(name="master", type="master", addresses=(jid["master"],))))
    blackboard = BlackboardAgent(jid["bb"], pw(jid["bb"]), port=ep.port,
                                 db_path=tmp / "bb.sqlite3", masters=(jid["master"],))
    analyst = ScriptedAnalyst(jid["analyst"], pw(jid["analyst"]), port=ep.port, width=WIDTH,
                              height=HEIGHT, tasks=TASKS)
    started = [await _start(a) for a in (repository, df, ams, blackboard, analyst)]
    session = aiohttp.ClientSession()
    blobs = BlobClient(session)
    master = MasterAgent(jid["master"], pw(jid["master"]), port=ep.port, blobs=blobs,
                         state_dir=tmp / "state", services=Services(
                             df=jid["df"], analyst=jid["analyst"], blackboard=jid["bb"],
                             repository_url=repository.base_url))
    master.agree_timeout = 3.0
    user = FipaAgent(jid["user"], pw(jid["user"]), port=ep.port)
    started += [await _start(master), await _start(user)]
    scene = await blobs.upload(repository.base_url, b"a scene the scripted agents never open")
    yield Farm(endpoint=ep, ams=jid["ams"], blackboard=jid["bb"], master=master, user=user,
               analyst=analyst, blobs=blobs, repository_url=repository.base_url, scene=scene)
    for agent in reversed(started):
        with contextlib.suppress(Exception):
            await agent.stop()
    await session.close()


@pytest.fixture
def quick_rounds(monkeypatch):
    """A cfp's reply-by of 1 s instead of 5 s: a round that waits for a late or silent bidder
    ends sooner (the protocol is the same)."""
    monkeypatch.setattr(master_module, "BID_DEADLINE_S", 1.0)


class Farm:
    _ids = itertools.count()

    def __init__(self, **parts) -> None:
        self.__dict__.update(parts)

    @contextlib.asynccontextmanager
    async def agents(self, **scripts):
        """Scripted render agents named by the keywords, joined to the platform (the DF's
        `render` service); they leave it afterwards."""
        agents = {}
        try:
            for name, script in scripts.items():
                agents[name] = await self.agent(name, script)
            yield agents
        finally:
            for agent in agents.values():
                with contextlib.suppress(Exception):
                    await agent.leave_platform()
                with contextlib.suppress(Exception):
                    await agent.stop()

    async def agent(self, name: str, script) -> ScriptedRenderAgent:
        jid = self.endpoint.unique_jid(name)
        agent = ScriptedRenderAgent(jid, self.endpoint.password_for(jid), port=self.endpoint.port,
                                    ams=self.ams, script=script, blobs=self.blobs,
                                    repository_url=self.repository_url,
                                    blackboard=self.blackboard)
        await _start(agent)
        await agent.join_platform()
        return agent

    def work(self, **fields) -> WorkRequest:
        fields.setdefault("scene", self.scene)
        fields.setdefault("tasks", len(TASKS))
        return WorkRequest(work_id=f"w{next(self._ids)}-{fields.pop('tag', 'work')}", **fields)

    async def render(self, work: WorkRequest, timeout: float = 60.0):
        """The user's fipa-request: agree, then work-result or work-failed."""
        return await self.user.request(self.master.address, work, ontology=RENDERING,
                                       timeout=timeout)

    async def report(self, outcome) -> dict:
        return json.loads(await self.blobs.fetch(outcome.content.report))

    async def image(self, outcome):
        from magarro.render.image_io import read_exr
        import tempfile
        from pathlib import Path

        data = await self.blobs.fetch(outcome.content.image_exr)
        with tempfile.TemporaryDirectory() as folder:
            path = Path(folder) / "image.exr"
            path.write_bytes(data)
            return await asyncio.to_thread(read_exr, path)

    async def rows(self, work_id: str) -> dict:
        """The Blackboard's rows of the work, by task, as the Master's peers read them."""
        outcome = await self.user.query(self.blackboard, BbQuery(id_work=work_id),
                                        ontology=BLACKBOARD)
        assert outcome.ok, outcome
        return {row.id_task: row for row in outcome.content.rows}
