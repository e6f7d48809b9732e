"""The service directory the client and the render agents share, against a real AMS, DF and Model
Repository on the embedded XMPP server."""

from __future__ import annotations

import asyncio

import pytest
import pytest_asyncio

from magarro.agents.repository import RepositoryAgent
from magarro.agents.service_directory import ServiceDirectory, ServiceUnavailable
from magarro.agents.upload_credentials import UploadCredentials
from magarro.ontology.agent_management import ApDescription, ApService
from magarro.platform.agent import FipaAgent
from magarro.platform.ams import AmsAgent

pytestmark = pytest.mark.timeout(60)


@pytest_asyncio.fixture(scope="module", loop_scope="session")
async def agents(embedded_xmpp, tmp_path_factory):
    ep, tmp_path = embedded_xmpp, tmp_path_factory.mktemp("directory")
    jids = {name: ep.unique_jid(name) for name in ("ams", "repo", "user")}
    ams = AmsAgent(jids["ams"], ep.password_for(jids["ams"]), port=ep.port,
                   platform_name="test", services=())
    credentials = UploadCredentials("k" * 32)
    repository = RepositoryAgent(jids["repo"], ep.password_for(jids["repo"]), port=ep.port,
                                 root=tmp_path / "blobs", credentials=credentials)
    user = FipaAgent(jids["user"], ep.password_for(jids["user"]), port=ep.port)
    started = []
    for agent in (ams, repository, user):
        await asyncio.wait_for(agent.start(auto_register=True), 15)
        started.append(agent)
    yield ams, repository, user
    for agent in reversed(started):
        await agent.stop()


@pytest.fixture
def platform(agents):
    """The agents, with a platform description that names no service yet."""
    ams = agents[0]
    ams.platform = ApDescription(name="test", services=())
    return agents


def _repository_service(repository) -> ApService:
    return ApService(name="repository", type="repository", addresses=(repository.address,))


async def test_service_directory__service_started_later__found_after_refresh_period(platform):
    # get-description names no repository -> None; the AMS adds it: not asked again within the
    # refresh period, asked again after it and found
    ams, repository, user = platform
    directory = ServiceDirectory(user, ams.address, refresh_after=0.5, timeout=5)
    await directory.describe()
    assert await directory.address_of("repository") is None
    ams.add_service(_repository_service(repository))
    assert await directory.address_of("repository") is None     # within the period: no ask
    await asyncio.sleep(0.6)
    assert await directory.address_of("repository") == repository.address
    with pytest.raises(ServiceUnavailable, match="names no master"):
        await directory.require("master")


async def test_service_directory__repository__blob_server_and_own_credential_asked_once(
        platform):
    # query-ref(repository-query) -> inform(repository-info) + X-upload-credential; kept
    ams, repository, user = platform
    ams.add_service(_repository_service(repository))
    directory = ServiceDirectory(user, ams.address, timeout=5)
    access = await directory.repository()
    assert access.base_url == repository.base_url and access.address == repository.address
    assert repository.credentials.holder(access.credential) == user.address
    assert await directory.repository() is access
    directory.forget("repository")                       # it did not answer: ask it again
    again = await directory.repository()
    assert again is not access and again.base_url == repository.base_url


async def test_service_directory__forgotten_service__looked_up_again_keeps_old_when_silent(
        platform):
    ams, repository, user = platform
    ams.add_service(_repository_service(repository))
    directory = ServiceDirectory(user, ams.address, refresh_after=0.0, timeout=5)
    assert await directory.address_of("repository") == repository.address
    moved = ApService(name="repository", type="repository", addresses=("elsewhere@test",))
    ams.add_service(moved)
    assert await directory.address_of("repository") == repository.address   # not stale yet
    directory.forget("repository")
    assert await directory.address_of("repository") == "elsewhere@test"


async def test_service_directory__no_ams__unavailable_names_it(embedded_xmpp, platform):
    _, _, user = platform
    nobody = embedded_xmpp.unique_jid("nobody-ams")
    directory = ServiceDirectory(user, nobody, timeout=1.0)
    with pytest.raises(ServiceUnavailable, match=f"no MAgarRO platform answers at {nobody}"):
        await directory.describe()
    assert await directory.address_of("repository") is None
