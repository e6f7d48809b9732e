"""Final images on disk: EXR (linear, through Mitsuba) and PNG (sRGB, through Pillow).

EXR reads and writes deadlock when drjit runs with 0 or 1 threads (docs/measured-facts.md
#mitsuba-391-and-drjit-150), so the
thread count is raised to at least 2 around them and restored afterwards. PNG is written from
numpy, never through `mi.util.write_bitmap`, which turns NaN black silently.
"""

from __future__ import annotations

import contextlib
import threading
from pathlib import Path

import numpy as np

_io_lock = threading.Lock()


@contextlib.contextmanager
def drjit_threads_at_least(count: int = 2):
    import drjit as dr

    with _io_lock:
        before = dr.thread_count()
        if before < count:
            dr.set_thread_count(count)
        try:
            yield
        finally:
            if before < count:
                dr.set_thread_count(before)


def write_exr(path: Path, image: np.ndarray) -> None:
    import mitsuba as mi

    _check(image, path)
    with drjit_threads_at_least(2):
        mi.Bitmap(np.ascontiguousarray(image, dtype=np.float32)).write(str(path))


def read_exr(path: Path) -> np.ndarray:
    import mitsuba as mi

    with drjit_threads_at_least(2):
        return np.array(mi.Bitmap(str(path)), dtype=np.float32)[..., :3]


def to_srgb8(image: np.ndarray) -> np.ndarray:
    linear = np.clip(np.nan_to_num(image, nan=0.0, posinf=1.0, neginf=0.0), 0.0, 1.0)
    srgb = np.where(linear <= 0.0031308, 12.92 * linear, 1.055 * np.power(linear, 1 / 2.4) - 0.055)
    return np.round(255 * srgb).astype(np.uint8)


def write_png(path: Path, image: np.ndarray) -> None:
    from PIL import Image

    _check(image, path)
    Image.fromarray(to_srgb8(image[..., :3])).save(str(path))


def write_grey_png(path: Path, grey: np.ndarray) -> None:
    from PIL import Image

    Image.fromarray(np.asarray(grey, dtype=np.uint8), mode="L").save(str(path))


def check_image(image: np.ndarray, what) -> None:
    """ValueError unless `image` is (h, w, >= 3) and finite (`what` names it in the message)."""
    _check(image, what)


def _check(image: np.ndarray, path: Path) -> None:
    if image.ndim != 3 or image.shape[2] < 3:
        raise ValueError(f"{path}: an image must be (h, w, 3), got {image.shape}")
    if not np.all(np.isfinite(image)):
        raise ValueError(f"{path}: refusing to write an image with NaN or Inf")
