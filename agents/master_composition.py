"""The Master's composition step (workflow step 7): tiles from the Repository into one image.

A tile is fetched and checked as soon as its result arrives (`fetch_tile`): a tile that cannot
be fetched, has the wrong shape or holds NaN/Inf is a failed task and is rendered again, so
composition only ever blends good tiles (`magarro.render.interpolation_band`). The image goes
back to the Repository as EXR (linear) and PNG (sRGB).
"""

from __future__ import annotations

import asyncio
import tempfile
from pathlib import Path

import numpy as np

from magarro.agents.blob_store import BlobClient, BlobError
from magarro.ontology.rendering import Analysis, BlobRef, TileResult


async def fetch_tile(blobs: BlobClient, tile: TileResult) -> tuple[np.ndarray | None, str]:
    """The tile's pixels and "" , or None and what is wrong with it."""
    from magarro.render.tile import pixels_from_npy

    grown = tile.spec.tile
    try:
        data = await blobs.fetch(tile.tile)
        pixels = await asyncio.to_thread(pixels_from_npy, data,
                                         shape=(grown.height, grown.width, 3))
    except (BlobError, ValueError) as error:
        return None, f"tile {tile.task_id} unusable: {error}"
    bad = int((~np.isfinite(pixels)).any(axis=-1).sum())
    if bad:
        return None, f"tile {tile.task_id} has {bad} NaN/Inf pixels"
    return pixels, ""


def _render_tile(tile: TileResult, pixels: np.ndarray):
    from magarro.render.rect import Rect
    from magarro.render.tile import TileResult as Tile, TileSettings

    spec = tile.spec
    r, g = spec.rect, spec.tile
    return Tile(task_id=int(tile.task_id) if tile.task_id.isdigit() else hash(tile.task_id),
                rect=Rect(r.x, r.y, r.width, r.height), grown=Rect(g.x, g.y, g.width, g.height),
                pixels=pixels, seconds=tile.t_real,
                settings=TileSettings(spp=spec.spp, max_depth=max(1, spec.max_depth)
                                      if spec.max_depth != -1 else -1, band=spec.band,
                                      seed=spec.seed),
                scene_digest=spec.scene_sha256, variant=spec.variant,
                width=spec.image_width, height=spec.image_height)


def _compose_and_write(tiles, width: int, height: int):
    from magarro.render.image_io import write_exr, write_png
    from magarro.render.interpolation_band import compose

    composition = compose(tiles, width, height)
    with tempfile.TemporaryDirectory(prefix="magarro-compose-") as folder:
        exr, png = Path(folder) / "image.exr", Path(folder) / "image.png"
        write_exr(exr, composition.image)
        write_png(png, composition.image)
        return composition, exr.read_bytes(), png.read_bytes()


def rebased(ref: BlobRef, repository_url: str) -> BlobRef:
    """`ref` served by the Repository at `repository_url`: blobs are named by digest, so a tile
    stored by an earlier run (whose server had another port) is fetched from today's."""
    return BlobRef(url=f"{repository_url.rstrip('/')}/blobs/{ref.sha256}", sha256=ref.sha256,
                   size=ref.size)


async def compose_work(blobs: BlobClient, repository_url: str, analysis: Analysis, progress,
                       pixels: dict) -> tuple[BlobRef, BlobRef, object]:
    """Blend every done task's tile; upload EXR and PNG. Tiles reused from an earlier run are
    fetched (and checked) here."""
    import msgspec

    tiles = []
    for task_id, finished in sorted(progress.done.items()):
        tile = finished.result
        data = pixels.get(task_id)
        if data is None:
            moved = msgspec.structs.replace(tile, tile=rebased(tile.tile, repository_url))
            data, problem = await fetch_tile(blobs, moved)
            if problem:
                raise ValueError(f"reused {problem}")
        tiles.append(_render_tile(tile, data))
    composition, exr, png = await asyncio.to_thread(
        _compose_and_write, tiles, analysis.image_width, analysis.image_height)
    exr_ref = await blobs.upload(repository_url, exr)
    png_ref = await blobs.upload(repository_url, png)
    return exr_ref, png_ref, composition
