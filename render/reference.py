"""A high-sample reference render of a scene, cached on disk by scene digest and settings.

The cache folder is `MAGARRO_CACHE_DIR/references` (default: the system temp folder's
`magarro-cache`), or the `cache_dir` given. Files are `.npy` (no EXR: no drjit thread issue).
"""

from __future__ import annotations

import hashlib
import os
import time
from pathlib import Path

import numpy as np

from magarro.render.scene import LoadedScene


def cache_folder(cache_dir: Path | None = None) -> Path:
    from magarro.render.cache import cache_root

    return cache_root(cache_dir) / "references"


def reference_key(scene: LoadedScene, *, spp: int, max_depth: int, seed: int) -> str:
    text = f"{scene.digest}:{scene.width}x{scene.height}:{spp}:{max_depth}:{scene.baseline.rr_depth}:{seed}:{scene.variant}"
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def reference_image(scene: LoadedScene, *, spp: int, max_depth: int | None = None, seed: int = 987_654,
                    cache_dir: Path | None = None) -> tuple[np.ndarray, Path, bool]:
    """(image, cache file, whether it came from the cache). Rendered in one call when missing."""
    depth = max_depth or scene.baseline.max_depth
    folder = cache_folder(cache_dir)
    path = folder / f"{scene.name}-{reference_key(scene, spp=spp, max_depth=depth, seed=seed)}.npy"
    if path.exists():
        try:
            image = np.load(path, allow_pickle=False)
            if image.shape == (scene.height, scene.width, 3) and np.all(np.isfinite(image)):
                return image, path, True
        except (OSError, ValueError):
            pass
    image = scene.render(spp=spp, max_depth=depth, seed=seed)
    folder.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp.npy")
    np.save(tmp, image, allow_pickle=False)
    os.replace(tmp, path)
    return image, path, False


def read_reference(path: Path) -> np.ndarray:
    """A reference image the user gives: EXR (linear) or a `.npy` array."""
    from magarro.render.image_io import read_exr

    path = Path(path)
    return read_exr(path) if path.suffix.lower() == ".exr" else np.load(path, allow_pickle=False)


def reference_for(scene: LoadedScene, *, path: Path | None = None, spp: int | None = None,
                  cache_dir: Path | None = None) -> tuple[np.ndarray, str]:
    """(reference image, what it is): the file at `path`, else the cached reference render at
    `spp` (default 4x the scene's baseline), rendered now when the cache has none."""
    if path is not None:
        return read_reference(path), str(path)
    spp = spp or 4 * scene.baseline.spp
    started = time.perf_counter()
    image, file, cached = reference_image(scene, spp=spp, cache_dir=cache_dir)
    how = "cached" if cached else f"rendered in {time.perf_counter() - started:.1f}s"
    return image, f"{file} ({spp} spp, {how})"
