"""The Model Repository's core: content-addressed blobs on disk, served over HTTP.

Scenes, tiles, images and reports travel out of band (XMPP servers cap stanzas, Prosody at
256 KiB by default, and ACL content here at 64 KiB, `magarro.platform.acl`): an ACL message
carries a `blob-ref` (URL, SHA-256, size) and the receiver fetches the bytes over HTTP and
checks them.

- `BlobStore`: blobs in a folder, named by their SHA-256 (`<root>/ab/abcd...`). A blob is written
  to a temporary file in `<root>/.tmp`, flushed to disk, checked (size limit, digest when one is
  expected) and only then renamed into place (`os.replace`, atomic on POSIX): a reader never sees
  a half-written blob, and a crash leaves only temporary files, removed at the next start.
- `BlobServer` (aiohttp, loopback, port 0 by default): `GET|HEAD /blobs/<sha256>`,
  `PUT /blobs/<sha256>` (the body must hash to the name: 400 otherwise), `POST /blobs` (the
  server names it). Uploads over the size limit get 413. PUT and POST answer the `blob-ref` as
  the magarro-rendering JSON term.
- `BlobClient`: fetches a `blob-ref` and checks size and digest of what arrived (so a corrupt or
  substituted blob is caught at both ends), and uploads with the credential it was given.

Who may write (docs/security.md): with `UploadCredentials`, PUT and POST need
`Authorization: Bearer <credential>`, a credential the Repository agent issued to one admitted
agent (`<bare JID>:<HMAC-SHA256(repository key, JID)>`, sent to it in the ACL parameter
`X-upload-credential`, never in a content, so never in the trace), and its holder must still be
admitted: anything else gets 401. Reads stay open to whoever knows a blob's SHA-256 (256 bits,
content addressed). The store has a total quota (`max_total_bytes`; 507 Insufficient Storage
beyond it, in-flight uploads counted), and `collect(keep, older_than)` drops every blob that no
work references any more (the Repository agent runs it periodically with the farm's roots).

Event loop: uploads are streamed in chunks of at most 256 KiB written straight to the temporary
file (a page-cache write, microseconds); the flush to disk and the rename run in a worker thread.
Downloads use aiohttp's non-blocking file response.
"""

from __future__ import annotations

import asyncio
import hashlib
import os
import re
import secrets
import threading
import time
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Iterable

import aiohttp
from aiohttp import web

from magarro.ontology.language import ContentError
from magarro.ontology.rendering import RENDERING, BlobRef

DEFAULT_MAX_BLOB_BYTES = 1 << 30   # 1 GiB: a scene with its meshes, or a 8K float tile
DEFAULT_MAX_TOTAL_BYTES = 8 << 30  # 8 GiB for everything a farm keeps
CHUNK_BYTES = 256 * 1024
_DIGEST = re.compile(r"^[0-9a-f]{64}$")


class BlobFault(StrEnum):
    BAD_DIGEST = "bad-digest"              # not a lower-case hex SHA-256
    NOT_FOUND = "not-found"
    TOO_LARGE = "too-large"
    DIGEST_MISMATCH = "digest-mismatch"    # the bytes do not hash to the name given
    SIZE_MISMATCH = "size-mismatch"
    UNAVAILABLE = "unavailable"            # the server did not answer or answered an error
    QUOTA_EXCEEDED = "quota-exceeded"      # the store's total would pass its quota
    UNAUTHORISED = "unauthorised"          # an upload without a valid credential


class BlobError(Exception):
    def __init__(self, fault: BlobFault, detail: str) -> None:
        super().__init__(f"{fault}: {detail}")
        self.fault = fault
        self.detail = detail


@dataclass(frozen=True, kw_only=True, slots=True)
class StoredBlob:
    sha256: str
    size: int


def check_digest(sha256: str) -> str:
    if not isinstance(sha256, str) or not _DIGEST.match(sha256):
        raise BlobError(BlobFault.BAD_DIGEST, f"{sha256!r} is not a lower-case hex SHA-256")
    return sha256


class BlobWriter:
    """One blob being written: `write` chunks, then `commit` (or `abort`). Not thread-safe.

    The bytes written are reserved in the store's quota as they come, unless the blob named by
    `expected_sha256` is stored already (a re-upload of the same content costs nothing)."""

    def __init__(self, store: BlobStore, expected_sha256: str | None) -> None:
        self._store = store
        self._expected = check_digest(expected_sha256) if expected_sha256 else None
        self._free = self._expected is not None and store.has(self._expected)
        self._hash = hashlib.sha256()
        self._size = 0   # bytes written
        self._held = 0   # of which reserved in the store's quota
        self._path = store._tmp / f"{secrets.token_hex(8)}.part"
        self._file = open(self._path, "xb")

    def write(self, chunk: bytes) -> None:
        if self._size + len(chunk) > self._store.max_blob_bytes:
            self.abort()
            raise BlobError(BlobFault.TOO_LARGE, f"more than {self._store.max_blob_bytes} bytes")
        if not self._free:
            if not self._store._reserve(len(chunk)):
                self.abort()
                raise BlobError(BlobFault.QUOTA_EXCEEDED,
                                f"the store holds {self._store.used_bytes} of its "
                                f"{self._store.max_total_bytes} bytes; this blob does not fit")
            self._held += len(chunk)
        self._size += len(chunk)
        self._hash.update(chunk)
        self._file.write(chunk)

    def commit(self) -> StoredBlob:
        """Checks the digest, flushes to disk and renames into place; idempotent per content."""
        digest = self._hash.hexdigest()
        if self._expected is not None and digest != self._expected:
            self.abort()
            raise BlobError(BlobFault.DIGEST_MISMATCH,
                            f"expected {self._expected}, the bytes hash to {digest}")
        self._file.flush()
        os.fsync(self._file.fileno())
        self._file.close()
        final = self._store.path(digest)
        final.parent.mkdir(exist_ok=True)
        replaced = final.is_file()
        os.replace(self._path, final)
        _fsync_dir(final.parent)
        held, self._held = self._held, 0
        self._store._settle(held, self._size, counted=not replaced)
        return StoredBlob(sha256=digest, size=self._size)

    def abort(self) -> None:
        if not self._file.closed:
            self._file.close()
        held, self._held = self._held, 0
        self._store._release(held)
        self._path.unlink(missing_ok=True)


class BlobStore:
    """Content-addressed blobs under `root` (see the module docstring). Methods block: call them
    from a worker thread in an agent (`asyncio.to_thread`), except `writer().write`."""

    def __init__(self, root: str | os.PathLike, *,
                 max_blob_bytes: int = DEFAULT_MAX_BLOB_BYTES,
                 max_total_bytes: int = DEFAULT_MAX_TOTAL_BYTES) -> None:
        if max_blob_bytes < 1 or max_total_bytes < 1:
            raise ValueError(f"max_blob_bytes and max_total_bytes must be positive, got "
                             f"{max_blob_bytes} and {max_total_bytes}")
        self.root = Path(root)
        self.max_blob_bytes = max_blob_bytes
        self.max_total_bytes = max_total_bytes
        self._tmp = self.root / ".tmp"
        self._tmp.mkdir(parents=True, exist_ok=True)
        for stale in self._tmp.glob("*.part"):  # left by a crash mid-write
            stale.unlink(missing_ok=True)
        self._lock = threading.Lock()   # writers write on the loop and commit in a thread
        self._reserved = 0              # bytes of uploads in flight
        self.used_bytes = sum(size for _, size, _ in self._blobs())

    # -- quota: committed bytes plus in-flight ones never pass max_total_bytes ---------------

    def _reserve(self, size: int) -> bool:
        with self._lock:
            if self.used_bytes + self._reserved + size > self.max_total_bytes:
                return False
            self._reserved += size
            return True

    def _release(self, size: int) -> None:
        with self._lock:
            self._reserved = max(0, self._reserved - size)

    def _settle(self, held: int, size: int, *, counted: bool) -> None:
        with self._lock:
            self._reserved = max(0, self._reserved - held)
            if counted:
                self.used_bytes += size

    def _blobs(self):
        """(sha256, size, mtime) of every stored blob."""
        for folder in self.root.iterdir():
            if len(folder.name) != 2 or not folder.is_dir():
                continue
            for path in folder.iterdir():
                if _DIGEST.match(path.name):
                    try:
                        info = path.stat()
                    except FileNotFoundError:
                        continue
                    yield path.name, info.st_size, info.st_mtime

    def collect(self, keep: set[str] | frozenset[str], *, older_than: float,
                now: float | None = None) -> tuple[StoredBlob, ...]:
        """Removes the blobs not in `keep` last written more than `older_than` seconds ago (an
        upload not yet referenced, e.g. a scene whose work-request is on its way, is younger);
        returns what it removed."""
        limit = (time.time() if now is None else now) - older_than
        removed = []
        for sha256, size, mtime in list(self._blobs()):
            if sha256 in keep or mtime > limit:
                continue
            try:
                self.path(sha256).unlink()
            except FileNotFoundError:
                continue
            with self._lock:
                self.used_bytes = max(0, self.used_bytes - size)
            removed.append(StoredBlob(sha256=sha256, size=size))
        return tuple(removed)

    def path(self, sha256: str) -> Path:
        check_digest(sha256)
        return self.root / sha256[:2] / sha256

    def has(self, sha256: str) -> bool:
        return self.path(sha256).is_file()

    def size(self, sha256: str) -> int:
        try:
            return self.path(sha256).stat().st_size
        except FileNotFoundError:
            raise BlobError(BlobFault.NOT_FOUND, sha256) from None

    def writer(self, expected_sha256: str | None = None) -> BlobWriter:
        return BlobWriter(self, expected_sha256)

    def put_chunks(self, chunks: Iterable[bytes], *,
                   expected_sha256: str | None = None) -> StoredBlob:
        writer = self.writer(expected_sha256)
        try:
            for chunk in chunks:
                writer.write(chunk)
        except BaseException:
            writer.abort()
            raise
        return writer.commit()

    def put_bytes(self, data: bytes, *, expected_sha256: str | None = None) -> StoredBlob:
        return self.put_chunks([data], expected_sha256=expected_sha256)

    def put_file(self, source: str | os.PathLike, *,
                 expected_sha256: str | None = None) -> StoredBlob:
        with open(source, "rb") as file:
            return self.put_chunks(iter(lambda: file.read(CHUNK_BYTES), b""),
                                   expected_sha256=expected_sha256)

    def read_bytes(self, sha256: str) -> bytes:
        try:
            return self.path(sha256).read_bytes()
        except FileNotFoundError:
            raise BlobError(BlobFault.NOT_FOUND, sha256) from None

    def verify(self, sha256: str) -> bool:
        """Whether the stored file still hashes to its name (bit rot, tampering)."""
        digest = hashlib.sha256()
        with open(self.path(sha256), "rb") as file:
            for chunk in iter(lambda: file.read(CHUNK_BYTES), b""):
                digest.update(chunk)
        return digest.hexdigest() == sha256


def _fsync_dir(folder: Path) -> None:
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class BlobServer:
    """The HTTP face of a `BlobStore`: `async with BlobServer(store) as server: server.base_url`.
    With `credentials` (magarro.agents.upload_credentials), uploads need one of theirs (401
    otherwise)."""

    def __init__(self, store: BlobStore, *, host: str = "127.0.0.1", port: int = 0,
                 advertise_host: str | None = None,
                 credentials=None) -> None:
        self.store = store
        self.credentials = credentials
        self._host, self._port = host, port
        self._advertise = advertise_host or host
        self._runner: web.AppRunner | None = None
        self.base_url = ""

    async def start(self) -> str:
        app = web.Application(client_max_size=self.store.max_blob_bytes)
        app.router.add_get("/blobs/{sha256}", self._get)
        app.router.add_put("/blobs/{sha256}", self._put)
        app.router.add_post("/blobs", self._post)
        self._runner = web.AppRunner(app, access_log=None)
        await self._runner.setup()
        site = web.TCPSite(self._runner, self._host, self._port)
        await site.start()
        port = self._runner.addresses[0][1]
        self.base_url = f"http://{self._advertise}:{port}"
        return self.base_url

    async def stop(self) -> None:
        if self._runner is not None:
            await self._runner.cleanup()
            self._runner = None

    async def __aenter__(self) -> BlobServer:
        await self.start()
        return self

    async def __aexit__(self, *exc) -> None:
        await self.stop()

    def ref(self, blob: StoredBlob) -> BlobRef:
        return BlobRef(url=f"{self.base_url}/blobs/{blob.sha256}", sha256=blob.sha256,
                       size=blob.size)

    async def _get(self, request: web.Request) -> web.StreamResponse:
        sha256 = request.match_info["sha256"]
        try:
            path = self.store.path(sha256)
        except BlobError as error:
            raise web.HTTPBadRequest(text=str(error)) from None
        if not path.is_file():
            raise web.HTTPNotFound(text=f"{BlobFault.NOT_FOUND}: {sha256}")
        return web.FileResponse(path, headers={
            "Content-Type": "application/octet-stream", "ETag": f'"{sha256}"',
            "X-Content-SHA256": sha256, "Cache-Control": "public, max-age=31536000, immutable"})

    async def _put(self, request: web.Request) -> web.Response:
        return await self._receive(request, request.match_info["sha256"])

    async def _post(self, request: web.Request) -> web.Response:
        return await self._receive(request, None)

    def _authorise(self, request: web.Request) -> None:
        if self.credentials is None:
            return
        scheme, _, credential = request.headers.get("Authorization", "").partition(" ")
        if scheme.lower() != "bearer" or self.credentials.holder(credential) is None:
            raise web.HTTPUnauthorized(
                headers={"WWW-Authenticate": 'Bearer realm="magarro-repository"'},
                text=f"{BlobFault.UNAUTHORISED}: uploads need the credential the Repository "
                     "agent issues to admitted agents (Authorization: Bearer ...); this one "
                     + ("is missing" if not credential else "is not valid or its agent is no "
                        "longer admitted"))

    async def _receive(self, request: web.Request, expected: str | None) -> web.Response:
        self._authorise(request)
        limit = self.store.max_blob_bytes
        if request.content_length is not None and request.content_length > limit:
            raise web.HTTPRequestEntityTooLarge(max_size=limit,
                                                actual_size=request.content_length)
        try:
            existed = expected is not None and self.store.has(expected)
            writer = self.store.writer(expected)
        except BlobError as error:
            raise web.HTTPBadRequest(text=str(error)) from None
        try:
            async for chunk in request.content.iter_chunked(CHUNK_BYTES):
                writer.write(chunk)
            blob = await asyncio.to_thread(writer.commit)
        except BlobError as error:
            writer.abort()
            if error.fault is BlobFault.TOO_LARGE:
                raise web.HTTPRequestEntityTooLarge(max_size=limit, actual_size=limit + 1,
                                                    text=str(error)) from None
            if error.fault is BlobFault.QUOTA_EXCEEDED:
                raise web.HTTPInsufficientStorage(text=str(error)) from None
            raise web.HTTPBadRequest(text=str(error)) from None
        except BaseException:
            writer.abort()
            raise
        # A blob stored already is received and checked all the same (the uploader is not
        # trusted), and the identical file is renamed over itself.
        return self._answer(blob, status=200 if existed else 201)

    def _answer(self, blob: StoredBlob, *, status: int) -> web.Response:
        return web.Response(status=status, text=RENDERING.encode(self.ref(blob)),
                            content_type="application/json")


class BlobClient:
    """Fetches and uploads blobs; every fetch checks size and digest of what arrived."""

    def __init__(self, session: aiohttp.ClientSession, *,
                 max_blob_bytes: int = DEFAULT_MAX_BLOB_BYTES) -> None:
        self._session = session
        self.max_blob_bytes = max_blob_bytes
        self._credentials: dict[str, str] = {}

    def remember_credential(self, base_url: str, credential: str | None) -> None:
        """The upload credential to present to the Repository at `base_url`."""
        if credential:
            self._credentials[base_url.rstrip("/")] = credential

    async def fetch(self, ref: BlobRef) -> bytes:
        """The blob's bytes, checked; BlobError otherwise."""
        chunks = []
        await self._stream(ref, chunks.append)
        return b"".join(chunks)

    async def fetch_into(self, ref: BlobRef, store: BlobStore) -> StoredBlob:
        """Copies the blob into a local store (its digest checked by the store on commit)."""
        if store.has(ref.sha256) and store.size(ref.sha256) == ref.size:
            return StoredBlob(sha256=ref.sha256, size=ref.size)
        writer = store.writer(ref.sha256)
        try:
            await self._stream(ref, writer.write)
            return await asyncio.to_thread(writer.commit)
        except BaseException:
            writer.abort()
            raise

    async def _stream(self, ref: BlobRef, sink) -> None:
        check_digest(ref.sha256)
        if ref.size > self.max_blob_bytes:
            raise BlobError(BlobFault.TOO_LARGE, f"{ref.sha256} is {ref.size} bytes, more than "
                                                 f"{self.max_blob_bytes}")
        digest, size = hashlib.sha256(), 0
        try:
            async with self._session.get(ref.url) as response:
                if response.status == 404:
                    raise BlobError(BlobFault.NOT_FOUND, f"{ref.url} answered 404")
                if response.status != 200:
                    raise BlobError(BlobFault.UNAVAILABLE, f"{ref.url} answered "
                                                           f"{response.status}")
                async for chunk in response.content.iter_chunked(CHUNK_BYTES):
                    size += len(chunk)
                    if size > ref.size:
                        raise BlobError(BlobFault.SIZE_MISMATCH, f"{ref.url} sent more than "
                                                                 f"the {ref.size} bytes named")
                    digest.update(chunk)
                    sink(chunk)
        except aiohttp.ClientError as error:
            raise BlobError(BlobFault.UNAVAILABLE, f"{ref.url}: {error}") from None
        if size != ref.size:
            raise BlobError(BlobFault.SIZE_MISMATCH, f"{ref.url} sent {size} bytes, "
                                                     f"{ref.size} named")
        if digest.hexdigest() != ref.sha256:
            raise BlobError(BlobFault.DIGEST_MISMATCH, f"{ref.url} sent bytes hashing to "
                                                       f"{digest.hexdigest()}, not {ref.sha256}")

    async def upload(self, base_url: str, data: bytes) -> BlobRef:
        """PUTs `data` under its digest; the answer must name exactly that blob."""
        if len(data) > self.max_blob_bytes:
            raise BlobError(BlobFault.TOO_LARGE, f"{len(data)} bytes, more than "
                                                 f"{self.max_blob_bytes}")
        sha256 = hashlib.sha256(data).hexdigest()
        url = f"{base_url.rstrip('/')}/blobs/{sha256}"
        credential = self._credentials.get(base_url.rstrip("/"))
        headers = {"Authorization": f"Bearer {credential}"} if credential else {}
        try:
            async with self._session.put(url, data=data, headers=headers) as response:
                text = await response.text()
                if response.status == 413:
                    raise BlobError(BlobFault.TOO_LARGE, f"{url}: {text}")
                if response.status == 401:
                    raise BlobError(BlobFault.UNAUTHORISED, f"{url}: {text}")
                if response.status == 507:
                    raise BlobError(BlobFault.QUOTA_EXCEEDED, f"{url}: {text}")
                if response.status not in (200, 201):
                    raise BlobError(BlobFault.UNAVAILABLE, f"{url} answered {response.status}: "
                                                           f"{text}")
        except aiohttp.ClientError as error:
            raise BlobError(BlobFault.UNAVAILABLE, f"{url}: {error}") from None
        try:
            ref = RENDERING.decode(text)
        except ContentError as error:
            raise BlobError(BlobFault.UNAVAILABLE, f"{url} answered no blob-ref: {error}") from None
        if not isinstance(ref, BlobRef) or ref.sha256 != sha256 or ref.size != len(data):
            raise BlobError(BlobFault.DIGEST_MISMATCH, f"{url} acknowledged {ref!r}, not "
                                                       f"{sha256} of {len(data)} bytes")
        return ref
