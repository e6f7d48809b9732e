"""One task rendered as a film crop of a loaded scene, grown by its interpolation band.

A `TileResult` carries everything needed to redo it: scene digest, variant, the task's
rectangle and the grown one, samples, depth, band and seed. Tiles travel as raw `.npy` arrays
(EXR I/O deadlocks with one drjit thread, docs/measured-facts.md#mitsuba-391-and-drjit-150).
"""

from __future__ import annotations

import io
import time
from dataclasses import dataclass

import numpy as np

from magarro.render.finite import nonfinite_pixels
from magarro.render.rect import Rectangle
from magarro.render.scene import MAX_SEED, LoadedScene


@dataclass(frozen=True, kw_only=True)
class TileSettings:
    """Per-task render settings: Ls (spp), Rl (max_depth), Ibs (band, pixels) and a seed."""

    spp: int
    max_depth: int
    band: int = 0
    seed: int = 0
    rr_depth: int = 5

    def __post_init__(self) -> None:
        if self.spp < 1:
            raise ValueError(f"spp must be >= 1, got {self.spp}")
        if self.max_depth < 1 and self.max_depth != -1:
            raise ValueError(f"max_depth must be >= 1 (or -1), got {self.max_depth}")
        if self.band < 0:
            raise ValueError(f"band must be >= 0, got {self.band}")
        if not 0 <= self.seed <= MAX_SEED:
            raise ValueError(f"seed must lie in [0, 2^32), got {self.seed}")
        if self.rr_depth < 1:
            raise ValueError(f"rr_depth must be >= 1, got {self.rr_depth}")


def task_seed(base: int, task_id: int) -> int:
    """A distinct seed per task (equal-size tiles with one seed would reuse random numbers)."""
    return (int(base) * 1_000_003 + int(task_id) * 7919 + 1) % (MAX_SEED + 1)


@dataclass(frozen=True, kw_only=True, eq=False)
class TileResult:
    """The linear float32 pixels (grown.height, grown.width, 3) of one task grown by its band."""

    task_id: int
    rect: Rectangle
    grown: Rectangle
    pixels: np.ndarray
    seconds: float
    settings: TileSettings
    scene_digest: str
    variant: str
    width: int
    height: int

    @property
    def nonfinite(self) -> int:
        """Pixels with a NaN or Inf channel."""
        return nonfinite_pixels(self.pixels)

    def record(self) -> dict:
        """Everything but the pixels, as JSON-friendly values (to redo or to ship beside them)."""
        s = self.settings
        return {"task_id": self.task_id, "rect": list(self.rect.as_tuple()), "grown": list(self.grown.as_tuple()),
                "seconds": self.seconds, "spp": s.spp, "max_depth": s.max_depth, "band": s.band, "seed": s.seed,
                "rr_depth": s.rr_depth, "scene_digest": self.scene_digest, "variant": self.variant,
                "width": self.width, "height": self.height}

    @classmethod
    def from_record(cls, record: dict, pixels: np.ndarray) -> "TileResult":
        grown = Rectangle(*record["grown"])
        if pixels.shape != (grown.height, grown.width, 3):
            raise ValueError(f"tile {record['task_id']}: pixels have shape {pixels.shape}, "
                             f"the grown rectangle needs {(grown.height, grown.width, 3)}")
        settings = TileSettings(spp=record["spp"], max_depth=record["max_depth"], band=record["band"],
                                seed=record["seed"], rr_depth=record.get("rr_depth", 5))
        return cls(task_id=record["task_id"], rect=Rectangle(*record["rect"]), grown=grown, pixels=pixels,
                   seconds=float(record["seconds"]), settings=settings, scene_digest=record["scene_digest"],
                   variant=record["variant"], width=record["width"], height=record["height"])


def render_tile(scene: LoadedScene, rect: Rectangle, settings: TileSettings, *, task_id: int = 0) -> TileResult:
    """Render `rect` grown by `settings.band` (clipped to the image). Thread-safe per scene."""
    grown = rect.grown(settings.band, scene.width, scene.height)
    started = time.perf_counter()
    pixels = scene.render(grown, spp=settings.spp, max_depth=settings.max_depth, seed=settings.seed,
                          rr_depth=settings.rr_depth)
    seconds = time.perf_counter() - started
    return TileResult(task_id=task_id, rect=rect, grown=grown, pixels=pixels, seconds=seconds,
                      settings=settings, scene_digest=scene.digest, variant=scene.variant,
                      width=scene.width, height=scene.height)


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
