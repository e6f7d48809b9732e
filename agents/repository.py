"""The Model Repository agent: where scenes, tiles and images are kept (workflow step 3).

Role: fipa-query responder for `repository-query` (magarro-rendering): it answers a
`repository-info` naming its HTTP blob server (`magarro.agents.blob_store`), where blobs are
stored by PUT/POST and fetched by GET, addressed by SHA-256 and checked at both ends. Large
payloads never travel in ACL. State owned: the blob folder and the HTTP server on loopback (or
the address it is told to bind, for render agents on other machines).
"""

from __future__ import annotations

from pathlib import Path

from magarro.agents.blob_store import DEFAULT_MAX_BLOB_BYTES, BlobServer, BlobStore
from magarro.ontology.rendering import ONTOLOGY_NAME, RepositoryInfo, RepositoryQuery
from magarro.platform.agent import FipaAgent
from magarro.platform.interaction import Incoming, Reply, inform, refuse


class RepositoryAgent(FipaAgent):
    """`RepositoryAgent(jid, password, root=folder, host="127.0.0.1", http_port=0)`; `base_url` is
    set once the agent has started."""

    def __init__(self, jid: str, password: str, *, root: Path, host: str = "127.0.0.1",
                 http_port: int = 0, max_blob_bytes: int = DEFAULT_MAX_BLOB_BYTES, **kwargs) -> None:
        super().__init__(jid, password, **kwargs)
        self.store = BlobStore(Path(root), max_blob_bytes=max_blob_bytes)
        self.server = BlobServer(self.store, host=host, port=http_port)
        self.max_blob_bytes = max_blob_bytes
        self.base_url = ""

    async def setup(self) -> None:
        self.base_url = await self.server.start()
        self.serve_queries(ONTOLOGY_NAME, self._on_query)

    async def stop(self) -> None:
        await super().stop()
        await self.server.stop()

    async def _on_query(self, incoming: Incoming) -> Reply:
        match incoming.content:
            case RepositoryQuery():
                return inform(RepositoryInfo(base_url=self.base_url,
                                             max_blob_bytes=self.max_blob_bytes))
            case other:
                return refuse(f"{type(other).__name__} is not a repository-query")
