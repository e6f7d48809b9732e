"""A render farm without render agents (AMS, DF, Repository, Blackboard, Analyst, Master, in this
process) on each test server, and attackers that are plain XMPP clients over real XMPP.

The attackers are the example client of docs/acl-over-xmpp.md (`docs/examples/acl_client.py`,
plain slixmpp, no magarro import): what a stranger who read the documents would write. They
never run as SPADE agents of this process, whose messages to the farm's agents would be handed
over in memory and never cross the server.
"""

from __future__ import annotations

import sys
import uuid
from pathlib import Path

import pytest_asyncio

EXAMPLES = Path(__file__).resolve().parents[2] / "docs" / "examples"
sys.path.insert(0, str(EXAMPLES))

from acl_client import PlainAclClient  # noqa: E402 (docs/examples, put on the path above)


@pytest_asyncio.fixture(scope="package", loop_scope="session")
async def farm(xmpp, tmp_path_factory):
    """A farm on the session's server (both kinds), with its own AMS and DF names, shared by
    the tests of this folder (each uses fresh names; what one changes it restores)."""
    from magarro.agents.farm import RenderFarm

    tag = uuid.uuid4().hex[:8]
    root = tmp_path_factory.mktemp("farm")
    async with RenderFarm(agents=0, xmpp=f"{xmpp.domain}:{xmpp.port}", runs_root=root / "runs",
                          state_dir=root / "state", ams_name=f"ams-{tag}",
                          df_name=f"df-{tag}") as running:
        yield running


@pytest_asyncio.fixture(loop_scope="session")
async def connect(xmpp):
    """`await connect(name=None, password=None)`: a plain client logged in (registering its
    account in-band), TLS verified against the server's certificate."""
    clients = []

    async def make(name: str | None = None, password: str | None = None) -> PlainAclClient:
        jid = f"{name or 'stranger-' + uuid.uuid4().hex[:8]}@{xmpp.domain}"
        client = PlainAclClient(jid, password or uuid.uuid4().hex,
                                ca_file=str(xmpp.certificate))
        clients.append(client)
        await client.start(xmpp.domain, xmpp.port)
        return client

    yield make
    for client in clients:
        client.disconnect()
