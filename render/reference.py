"""A high-sample reference render of a scene, cached on disk by scene digest and settings.

The cache folder is `MAGARRO_CACHE_DIR/references` (default: the system temp folder's
`magarro-cache`), or the `cache_dir` given. Files are `.npy` (no EXR: no drjit thread issue).
"""

from __future__ import annotations

import hashlib
import os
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
