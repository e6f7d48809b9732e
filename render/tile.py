"""One task rendered as a film crop of a loaded scene, grown by its interpolation band.

A `RenderedTile` is the pixels of one task with its `tile-spec` (`magarro.ontology.rendering.
TileSpec`, the same spec an agent's `tile-result` carries): everything needed to redo it, scene
digest, variant, the task's rectangle, band, samples, depth and seed. Tiles travel as raw `.npy`
arrays (EXR I/O deadlocks with one drjit thread, docs/measured-facts.md#mitsuba-391-and-drjit-150).
"""

from __future__ import annotations

import io
import time
from dataclasses import dataclass

import numpy as np

from magarro.ontology.rectangle import Rectangle
from magarro.ontology.rendering import TileSpec, check
from magarro.render.finite import nonfinite_pixels
from magarro.render.scene import MAX_SEED, LoadedScene


def task_seed(base: int, task_id: int) -> int:
    """A distinct seed per task (equal-size tiles with one seed would reuse random numbers)."""
    return (int(base) * 1_000_003 + int(task_id) * 7919 + 1) % (MAX_SEED + 1)


@dataclass(frozen=True, kw_only=True, eq=False)
class RenderedTile:
    """The linear float32 pixels (spec.tile.height, spec.tile.width, 3) of one task grown by its
    band (`spec.tile`), rendered in `seconds`."""

    task_id: int | str
    spec: TileSpec
    pixels: np.ndarray
    seconds: float

    @property
    def nonfinite(self) -> int:
        """Pixels with a NaN or Inf channel."""
        return nonfinite_pixels(self.pixels)

    def record(self) -> dict:
        """Everything but the pixels, as JSON-friendly values (to redo or to ship beside them)."""
        s = self.spec
        return {"task_id": self.task_id, "rect": list(s.rect.as_tuple()),
                "grown": list(s.tile.as_tuple()), "seconds": self.seconds, "spp": s.spp,
                "max_depth": s.max_depth, "band": s.band, "seed": s.seed, "rr_depth": s.rr_depth,
                "scene_digest": s.scene_sha256, "variant": s.variant, "width": s.image_width,
                "height": s.image_height}


def render_tile(scene: LoadedScene, rect: Rectangle, *, spp: int, max_depth: int, band: int = 0,
                seed: int = 0, rr_depth: int | None = None,
                task_id: int | str = 0) -> RenderedTile:
    """Render `rect` grown by `band` (clipped to the image) with these settings (`rr_depth`
    None: the scene's); a setting out of range is a ValueError naming it. Thread-safe per scene."""
    spec = check(TileSpec(
        scene_sha256=scene.digest, image_width=scene.width, image_height=scene.height, rect=rect,
        band=band, spp=spp, max_depth=max_depth, seed=seed, variant=scene.variant,
        rr_depth=scene.baseline.rr_depth if rr_depth is None else rr_depth))
    started = time.perf_counter()
    pixels = scene.render(spec.tile, spp=spec.spp, max_depth=spec.max_depth, seed=spec.seed,
                          rr_depth=spec.rr_depth)
    return RenderedTile(task_id=task_id, spec=spec, pixels=pixels,
                        seconds=time.perf_counter() - started)


def pixels_to_npy(pixels: np.ndarray) -> bytes:
    """The pixels as `.npy` bytes (float32, no pickle)."""
    buffer = io.BytesIO()
    np.save(buffer, np.ascontiguousarray(pixels, dtype=np.float32), allow_pickle=False)
    return buffer.getvalue()


def pixels_from_npy(data: bytes, *, shape: tuple[int, int, int] | None = None) -> np.ndarray:
    """Pixels from `.npy` bytes; a wrong dtype, rank or `shape` is a ValueError, never a pickle."""
    try:
        array = np.load(io.BytesIO(data), allow_pickle=False)
    except Exception as error:
        raise ValueError(f"not a .npy pixel array: {error}") from None
    if array.dtype != np.float32 or array.ndim != 3 or array.shape[2] != 3:
        raise ValueError(f"tile pixels must be float32 (h, w, 3), got {array.dtype} {array.shape}")
    if shape is not None and tuple(array.shape) != tuple(shape):
        raise ValueError(f"tile pixels have shape {array.shape}, expected {tuple(shape)}")
    return array
