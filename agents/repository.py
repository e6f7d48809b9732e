"""The Model Repository agent: where scenes, tiles and images are kept (workflow step 3).

Role: fipa-query responder for `repository-query` (magarro-rendering): it answers a
`repository-info` naming its HTTP blob server (`magarro.agents.blob_store`), where blobs are
stored by PUT/POST and fetched by GET, addressed by SHA-256 and checked at both ends. Large
payloads never travel in ACL. State owned: the blob folder and the HTTP server on loopback, or
on the address it is told to bind for render agents on other machines; `base_url` names
`advertise_host` (default: the bound address), which those agents must reach.

Who may write (docs/security.md): with `credentials` (magarro.agents.upload_credentials), the
query is answered only to admitted agents (`admission`, the AMS; anyone else is refused
`unauthorised`), and the inform carries that agent's upload credential in the ACL parameter
`X-upload-credential`; the blob server takes uploads only with one, within `max_total_bytes`.
Garbage collection: every `gc_period` seconds the blobs that no work references (`roots()`, the
digests the farm's Blackboard and running works name) and that are older than `gc_grace` are
removed, so an upload that no work ever uses does not stay.
"""

from __future__ import annotations

import asyncio
from collections.abc import Awaitable, Callable
from pathlib import Path

from magarro.agents.blob_store import (
    DEFAULT_MAX_BLOB_BYTES, DEFAULT_MAX_TOTAL_BYTES, BlobServer, BlobStore,
)
from magarro.agents.upload_credentials import UPLOAD_CREDENTIAL_PARAM, UploadCredentials
from magarro.ontology.errors import ERROR_ONTOLOGY, error_content
from magarro.ontology.rendering import ONTOLOGY_NAME, RepositoryInfo, RepositoryQuery
from magarro.platform.admission import not_admitted
from magarro.platform.activities import run_every
from magarro.platform.agent import FipaAgent
from magarro.platform.interaction import Incoming, Reply, inform, refuse

GC_PERIOD_S = 300.0
GC_GRACE_S = 3600.0  # an upload's time to be named by a work (a scene before its work-request)


class RepositoryAgent(FipaAgent):
    """`RepositoryAgent(jid, password, root=folder, host="127.0.0.1", http_port=0,
    advertise_host=None)`; `base_url` is set once the agent has started."""

    def __init__(self, jid: str, password: str, *, root: Path, host: str = "127.0.0.1",
                 http_port: int = 0, advertise_host: str | None = None, max_blob_bytes: int = DEFAULT_MAX_BLOB_BYTES,
                 max_total_bytes: int = DEFAULT_MAX_TOTAL_BYTES,
                 credentials: UploadCredentials | None = None,
                 roots: Callable[[], Awaitable[set[str]]] | None = None,
                 gc_period: float = GC_PERIOD_S, gc_grace: float = GC_GRACE_S, **kwargs) -> None:
        super().__init__(jid, password, **kwargs)
        self.store = BlobStore(Path(root), max_blob_bytes=max_blob_bytes,
                               max_total_bytes=max_total_bytes)
        self.credentials = credentials
        self.server = BlobServer(self.store, host=host, port=http_port, credentials=credentials,
                                 advertise_host=advertise_host)
        self.max_blob_bytes = max_blob_bytes
        self.roots = roots
        self.gc_period, self.gc_grace = gc_period, gc_grace
        self.base_url = ""

    async def setup(self) -> None:
        self.base_url = await self.server.start()
        self.serve_queries(ONTOLOGY_NAME, self._on_query)
        if self.roots is not None:  # first sweep one period after start: the farm is up then
            run_every(self, self.gc_period, self.collect, first_after=self.gc_period)

    async def stop(self) -> None:
        await super().stop()
        await self.server.stop()

    async def collect(self) -> int:
        """One garbage collection; the number of blobs removed."""
        if self.roots is None:
            return 0
        keep = await self.roots()
        removed = await asyncio.to_thread(self.store.collect, keep, older_than=self.gc_grace)
        if removed:
            self.log.info("removed %d blobs (%d bytes) that no work references",
                          len(removed), sum(b.size for b in removed))
        return len(removed)

    async def _on_query(self, incoming: Incoming) -> Reply:
        match incoming.content:
            case RepositoryQuery() if self.credentials is not None and \
                    not self.credentials.may_hold(incoming.sender):
                return refuse(error_content(not_admitted(incoming.sender, "use the Repository")),
                              ontology=ERROR_ONTOLOGY)
            case RepositoryQuery():
                info = RepositoryInfo(base_url=self.base_url, max_blob_bytes=self.max_blob_bytes)
                if self.credentials is None:
                    return inform(info)
                return inform(info, user_params=(
                    (UPLOAD_CREDENTIAL_PARAM, self.credentials.issue(incoming.sender)),))
            case other:
                return refuse(error_content(f"{type(other).__name__} is not a repository-query"),
                              ontology=ERROR_ONTOLOGY)
