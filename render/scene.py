"""A scene loaded once into Mitsuba, rendered many times as film crops (tiles).

`load_scene` is the one entry point for built-in scenes (by name: `cornell`, `hetero`) and for
users' Mitsuba XML files. The `LoadedScene` handle serialises every render with a lock, because a
render changes the film's crop through `mi.traverse`: it is safe to call from worker threads.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from magarro.render.rect import Rect
from magarro.render.variant import select_variant
from magarro.scenes import BUILTINS, PAPER, Baseline, builder

MAX_SEED = 2**32 - 1


class SceneError(ValueError):
    """A scene that cannot be loaded or rendered as asked; the message names file and problem."""


@dataclass(frozen=True)
class SurfaceMasks:
    """What each pixel's camera ray hits, at the resolution it was sampled (rows, columns).

    `background`: the ray leaves the scene (one cheap ray). `delta`: it hits a specular or
    transmissive surface (mirror, glass), which needs depth.
    """

    background: np.ndarray
    delta: np.ndarray


class LoadedScene:
    """One Mitsuba scene in memory with its identity (digest), variant, size and baseline."""

    def __init__(self, *, name: str, digest: str, variant: str, baseline: Baseline, mi_scene) -> None:
        import mitsuba as mi

        self.name = name
        self.digest = digest
        self.variant = variant
        self.baseline = baseline
        self._scene = mi_scene
        self._lock = threading.Lock()
        sensor = mi_scene.sensors()[0]
        self._sensor = sensor
        self._params = mi.traverse(sensor)
        size = sensor.film().size()
        self.width, self.height = int(size[0]), int(size[1])
        radius = float(sensor.film().rfilter().radius())
        # Pixels within this margin of a crop's edge miss filter splats from outside the crop:
        # tiles are rendered this much larger and trimmed, so their pixels equal a full render's.
        self.filter_margin = max(0, math.ceil(radius - 0.5))
        self._integrator_type = "volpath" if "Volumetric" in str(mi_scene.integrator()) else "path"
        self._integrators: dict[tuple[int, int], object] = {}

    def __repr__(self) -> str:
        return (f"LoadedScene({self.name!r}, {self.width}x{self.height}, digest={self.digest[:12]}, "
                f"variant={self.variant}, baseline={self.baseline})")

    def render(self, rect: Rect | None = None, *, spp: int, max_depth: int, seed: int = 0,
               rr_depth: int | None = None) -> np.ndarray:
        """Linear float32 pixels (h, w, 3) of `rect` (default: the whole image).

        The film crop is set to `rect` grown by the filter margin, the margin trimmed afterwards.
        """
        rect = rect or Rect(0, 0, self.width, self.height)
        if not rect.inside(self.width, self.height):
            raise SceneError(f"{self.name}: rectangle {rect} lies outside the {self.width}x{self.height} image")
        if spp < 1:
            raise SceneError(f"{self.name}: spp must be >= 1, got {spp}")
        if max_depth < 1 and max_depth != -1:
            raise SceneError(f"{self.name}: max_depth must be >= 1 (or -1), got {max_depth}")
        if not 0 <= seed <= MAX_SEED:
            raise SceneError(f"{self.name}: seed must lie in [0, 2^32), got {seed}")
        import mitsuba as mi

        crop = rect.grown(self.filter_margin, self.width, self.height)
        integrator = self._integrator(max_depth, rr_depth or self.baseline.rr_depth)
        with self._lock:
            self._set_crop(crop)
            image = mi.render(self._scene, spp=int(spp), seed=int(seed), integrator=integrator)
            pixels = np.array(image, dtype=np.float32)  # forces the lazy tensor: time after this
        pixels = pixels.reshape(crop.h, crop.w, -1)[..., :3]
        top, left = rect.y - crop.y, rect.x - crop.x
        return np.ascontiguousarray(pixels[top:top + rect.h, left:left + rect.w])

    def surface_masks(self, width: int, height: int) -> SurfaceMasks:
        """One camera ray through each pixel centre of a `width` x `height` grid over the image."""
        import drjit as dr
        import mitsuba as mi

        u = (np.arange(width) + 0.5) / width
        v = (np.arange(height) + 0.5) / height
        uu, vv = (a.ravel() for a in np.meshgrid(u, v))
        with self._lock:
            self._set_crop(Rect(0, 0, self.width, self.height))
            if self.variant.startswith("scalar"):
                hits = [self._hit_scalar(float(a), float(b)) for a, b in zip(uu, vv)]
                background = np.array([h[0] for h in hits], dtype=bool)
                delta = np.array([h[1] for h in hits], dtype=bool)
            else:
                ray, _ = self._sensor.sample_ray(0.0, 0.5, mi.Point2f(mi.Float(uu), mi.Float(vv)),
                                                 mi.Point2f(0.5, 0.5))
                si = self._scene.ray_intersect(ray)
                valid = si.is_valid()
                flags = si.bsdf(ray).flags()
                delta_j = valid & mi.has_flag(flags, mi.BSDFFlags.Delta)
                dr.eval(valid, delta_j)
                background = ~np.array(valid, dtype=bool)
                delta = np.array(delta_j, dtype=bool)
        return SurfaceMasks(background.reshape(height, width), delta.reshape(height, width))

    def path_counts(self, width: int, height: int, *, spp: int, max_depth: int, seed: int = 0):
        """Ray-query counts per sample of each pixel of a `width` x `height` grid (see path_cost)."""
        from magarro.render.path_cost import path_counts

        if self.variant.startswith("scalar"):
            raise SceneError(f"{self.name}: path statistics need a vectorised variant, not {self.variant}")
        with self._lock:
            self._set_crop(Rect(0, 0, self.width, self.height))
            return path_counts(self._scene, self._sensor, width, height, spp=spp, max_depth=max_depth,
                               rr_depth=self.baseline.rr_depth, seed=seed)

    def _hit_scalar(self, u: float, v: float) -> tuple[bool, bool]:
        import mitsuba as mi

        ray, _ = self._sensor.sample_ray(0.0, 0.5, mi.Point2f(u, v), mi.Point2f(0.5, 0.5))
        si = self._scene.ray_intersect(ray)
        if not si.is_valid():
            return True, False
        return False, bool(mi.has_flag(si.bsdf(ray).flags(), mi.BSDFFlags.Delta))

    def _set_crop(self, crop: Rect) -> None:
        self._params["film.crop_offset"] = [crop.x, crop.y]
        self._params["film.crop_size"] = [crop.w, crop.h]
        self._params.update()

    def _integrator(self, max_depth: int, rr_depth: int):
        import mitsuba as mi

        key = (int(max_depth), int(rr_depth))
        if key not in self._integrators:
            self._integrators[key] = mi.load_dict({"type": self._integrator_type,
                                                   "max_depth": key[0], "rr_depth": key[1]})
        return self._integrators[key]


def load_scene(source: str | Path, *, width: int | None = None, height: int | None = None,
               baseline: Baseline | None = None, variant: str | None = None,
               options: dict | None = None) -> LoadedScene:
    """Load a built-in scene by name or a Mitsuba XML file by path.

    `width`/`height` override the image size, `baseline` the scene's own settings (built-ins:
    the paper's 8 bounces and 1024 spp; XML files: their integrator's depth and sampler's count).
    `options` go to a built-in's builder (e.g. `light_scale`, `black` for the Cornell box).
    """
    chosen = select_variant(variant)
    text = str(source)
    if text in BUILTINS:
        return _load_builtin(text, width, height, baseline, chosen, dict(options or {}))
    if options:
        raise SceneError(f"{text}: builder options apply only to built-in scenes ({', '.join(BUILTINS)})")
    return _load_xml(Path(text), width, height, baseline, chosen)


def _load_builtin(name, width, height, baseline, variant, options) -> LoadedScene:
    import mitsuba as mi

    size = {k: v for k, v in (("width", width), ("height", height)) if v is not None}
    try:
        scene_dict = builder(name)(**size, **options)
    except TypeError as error:
        raise SceneError(f"{name}: bad option for the built-in scene: {error}") from None
    except ValueError as error:
        raise SceneError(f"{name}: {error}") from None
    chosen = baseline or PAPER
    key = json.dumps({"builtin": name, "size": size, "options": options, "v": 1}, sort_keys=True)
    digest = hashlib.sha256(key.encode()).hexdigest()
    return LoadedScene(name=name, digest=digest, variant=variant, baseline=chosen, mi_scene=mi.load_dict(scene_dict))


def _load_xml(path: Path, width, height, baseline, variant) -> LoadedScene:
    import mitsuba as mi

    if not path.is_file():
        known = f" (and it is not a built-in scene: {', '.join(BUILTINS)})" if path.suffix == "" else ""
        raise SceneError(f"{path}: no such scene file{known}")
    try:
        data = path.read_bytes()
        scene = mi.load_file(str(path))
    except Exception as error:  # Mitsuba raises RuntimeError with a long parser message
        first = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        raise SceneError(f"{path}: Mitsuba could not load it: {first}") from None
    if not scene.sensors():
        raise SceneError(f"{path}: the scene has no sensor (camera)")
    if width is not None or height is not None:
        params = mi.traverse(scene.sensors()[0])
        old = params["film.size"]
        new = [int(width or old[0]), int(height or old[1])]
        params["film.size"] = new
        params["film.crop_size"] = new
        params["film.crop_offset"] = [0, 0]
        params.update()
    chosen = baseline or _xml_baseline(scene)
    digest = hashlib.sha256(data + json.dumps([width, height]).encode()).hexdigest()
    return LoadedScene(name=path.name, digest=digest, variant=variant, baseline=chosen, mi_scene=scene)


def _xml_baseline(scene) -> Baseline:
    match = re.search(r"max_depth\s*=\s*(-?\d+)", str(scene.integrator()))
    rr = re.search(r"rr_depth\s*=\s*(\d+)", str(scene.integrator()))
    spp = int(scene.sensors()[0].sampler().sample_count())
    return Baseline(spp=max(1, spp), max_depth=int(match.group(1)) if match else PAPER.max_depth,
                    rr_depth=int(rr.group(1)) if rr else 5)
