"""The loaded scenes of one agent process: fetched, checked, unpacked and loaded once each.

The Analyst and every render agent need a work's scene as a `LoadedScene`; `SceneCache` is the
one way they get it:

- *fetch*: the package's blob from the Model Repository (`BlobClient`: size and SHA-256 of the
  bytes checked against the `blob-ref`, so a scene is never loaded from bytes nobody named);
- *unpack*: XML scenes into the cache folder of the package's digest
  (`magarro.render.cache.scene_folder`), shared with the other processes of this machine and
  reused when already unpacked (`magarro.agents.scene_package.unpack_scene`);
- *load guarded*: under the process's Mitsuba lock, in a worker thread (Mitsuba's parser sets
  the process-wide file resolver: a load beside a render crashed an agent process);
- *keep*: the last `keep` scenes by (digest, variant); concurrent asks for one scene share
  one load.

Every refusal is a `SceneUnavailable` whose `kind` is the rendering ontology's failure kind
(`digest-mismatch` when the bytes are not the ones named, `scene-unavailable` otherwise) and
whose `detail` says why, so each agent turns it into its own failure message.
"""

from __future__ import annotations

import asyncio
import logging
from collections import OrderedDict
from pathlib import Path

from magarro.agents.blob_store import BlobClient, BlobError, BlobFault
from magarro.ontology.rendering import BlobRef, FailureKind


class SceneUnavailable(Exception):
    """A scene that could not be fetched, checked or loaded: `kind` and `detail`."""

    def __init__(self, kind: FailureKind, detail: str) -> None:
        super().__init__(f"{kind.value}: {detail}")
        self.kind = kind
        self.detail = detail


def _kind_of(error: BlobError) -> FailureKind:
    if error.fault in (BlobFault.DIGEST_MISMATCH, BlobFault.SIZE_MISMATCH):
        return FailureKind.DIGEST_MISMATCH
    return FailureKind.SCENE_UNAVAILABLE


class SceneCache:
    """`SceneCache(blobs, mitsuba=lock, keep=2, cache_dir=None, variant=None)`;
    `await cache.scene(ref)` is the loaded scene of the package `ref` names."""

    def __init__(self, blobs: BlobClient, *, mitsuba: asyncio.Lock, keep: int = 2,
                 cache_dir: Path | None = None, variant: str | None = None,
                 log: logging.Logger | None = None) -> None:
        if keep < 1:
            raise ValueError(f"keep {keep}: a scene cache keeps at least one scene")
        self.blobs = blobs
        self.mitsuba = mitsuba
        self.keep = keep
        self.cache_dir = cache_dir
        self.variant = variant
        self.log = log or logging.getLogger("magarro.scene_cache")
        self._loaded: OrderedDict[tuple[str, str], object] = OrderedDict()
        self._loading: dict[tuple[str, str], asyncio.Future] = {}

    def _key(self, sha256: str, variant: str | None) -> tuple[str, str]:
        return sha256, variant or self.variant or ""

    async def scene(self, ref: BlobRef, *, variant: str | None = None):
        """The loaded scene of `ref` (in `variant`, default the cache's); SceneUnavailable."""
        key = self._key(ref.sha256, variant)
        if key in self._loaded:
            self._loaded.move_to_end(key)
            return self._loaded[key]
        loading = self._loading.get(key)
        if loading is None:
            loading = asyncio.ensure_future(self._load(ref, key))
            self._loading[key] = loading
            loading.add_done_callback(lambda _: self._loading.pop(key, None))
        return await asyncio.shield(loading)

    async def _load(self, ref: BlobRef, key: tuple[str, str]):
        from magarro.agents.scene_package import ScenePackageError, unpack_scene
        from magarro.render.cache import scene_folder
        from magarro.render.scene import SceneError
        from magarro.render.variant import VariantError

        try:
            data = await self.blobs.fetch(ref)
        except BlobError as error:
            raise SceneUnavailable(_kind_of(error), error.detail) from None
        try:
            folder = scene_folder(ref.sha256, self.cache_dir)
            async with self.mitsuba:
                scene = await asyncio.to_thread(unpack_scene, data, folder,
                                                variant=key[1] or None)
        except (ScenePackageError, SceneError, VariantError, ValueError) as error:
            raise SceneUnavailable(FailureKind.SCENE_UNAVAILABLE, f"blob {ref.sha256[:12]} is "
                                   f"not a loadable scene: {error}") from None
        self.put(ref.sha256, scene, variant=key[1] or None)
        self.log.info("scene %s loaded: %s", ref.sha256[:12], scene)
        return scene

    def put(self, sha256: str, scene, *, variant: str | None = None) -> None:
        """Keeps `scene` as the one of package `sha256` (dropping the least recently used)."""
        self._loaded[self._key(sha256, variant)] = scene
        self._loaded.move_to_end(self._key(sha256, variant))
        while len(self._loaded) > self.keep:
            self._loaded.popitem(last=False)

    def loaded(self, sha256: str, *, variant: str | None = None):
        """The scene of package `sha256` if it is loaded now, else None (nothing is fetched)."""
        return self._loaded.get(self._key(sha256, variant))

    def latest(self):
        """The scene used last, or None."""
        return next(reversed(self._loaded.values()), None)

    def drop(self, sha256: str, *, variant: str | None = None) -> None:
        self._loaded.pop(self._key(sha256, variant), None)

    def clear(self) -> None:
        self._loaded.clear()

    def __len__(self) -> int:
        return len(self._loaded)
