"""A scene loaded once into Mitsuba, rendered many times as film crops (tiles).

`load_scene` is the one entry point for built-in scenes (by name: `cornell`, `hetero`) and for
users' Mitsuba XML files. The `LoadedScene` handle serialises every render with a lock, because a
render changes the film's crop through `mi.traverse`: it is safe to call from worker threads.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from magarro.ontology.rectangle import Rectangle
from magarro.render.scene_xml import (
    IntegratorNode, XmlSceneError, depths_of, integrator_tree_of, integrator_with_depth, parse_xml,
)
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

    def __init__(self, *, name: str, digest: str, variant: str, baseline: Baseline, mi_scene,
                 integrator_tree: IntegratorNode | None = None, data_files=(), xml_files=()) -> None:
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
        # The scene's own integrator tree (None: the scene names none, Mitsuba renders `path`).
        self._tree = integrator_tree
        self.own_depths = depths_of(integrator_tree, mi_scene.integrator())
        self._integrators: dict[tuple[int, int], object] = {}
        self.depth_applies = True   # False once a rebuild showed that no leaf takes a depth
        self.data_files = tuple(data_files)
        self.xml_files = tuple(xml_files)

    @property
    def sensor(self):
        """The scene's first sensor (its film, filter and sampler are the baseline's)."""
        return self._sensor

    @property
    def integrator_description(self) -> str:
        """The scene's own integrator as Mitsuba parsed it, e.g. `aov(aovs=..; inner: path(..))`."""
        return self._tree.describe() if self._tree is not None else "path (Mitsuba's default)"

    @property
    def splats_to_film(self) -> bool:
        """Whether the integrator splats samples anywhere on the film (the particle tracer). A
        crop of such a scene still matches plain Mitsuba (tests/scenes), but each crop traces
        light paths through the whole scene and keeps only the splats that land inside it:
        splitting such a work by samples over the whole image wastes none of them."""
        import mitsuba as mi

        return isinstance(self._scene.integrator(), mi.AdjointIntegrator)

    def __repr__(self) -> str:
        return (f"LoadedScene({self.name!r}, {self.width}x{self.height}, digest={self.digest[:12]}, "
                f"variant={self.variant}, baseline={self.baseline})")

    def render(self, rect: Rectangle | None = None, *, spp: int, max_depth: int, seed: int = 0,
               rr_depth: int | None = None) -> np.ndarray:
        """Linear float32 pixels (h, w, 3) of `rect` (default: the whole image).

        The film crop is set to `rect` grown by the filter margin, the margin trimmed afterwards.
        """
        rect = rect or Rectangle(0, 0, self.width, self.height)
        if not rect.fits(self.width, self.height):
            raise SceneError(f"{self.name}: rectangle {rect} lies outside the {self.width}x{self.height} image")
        if spp < 1:
            raise SceneError(f"{self.name}: spp must be >= 1, got {spp}")
        if max_depth < 1 and max_depth != -1:
            raise SceneError(f"{self.name}: max_depth must be >= 1 (or -1), got {max_depth}")
        if not 0 <= seed <= MAX_SEED:
            raise SceneError(f"{self.name}: seed must lie in [0, 2^32), got {seed}")
        import mitsuba as mi

        crop = rect.grown(self.filter_margin, self.width, self.height)
        integrator = self.integrator(max_depth, rr_depth or self.baseline.rr_depth)
        with self._lock:
            self._set_crop(crop)
            image = mi.render(self._scene, spp=int(spp), seed=int(seed), integrator=integrator)
            pixels = np.array(image, dtype=np.float32)  # forces the lazy tensor: time after this
        pixels = pixels.reshape(crop.height, crop.width, -1)[..., :3]
        top, left = rect.y - crop.y, rect.x - crop.x
        return np.ascontiguousarray(pixels[top:top + rect.height, left:left + rect.width])

    def render_sums(self, rects, *, spp: int, seed: int, max_depth: int, rr_depth: int,
                    weight: float = 1.0, counts=None):
        """Exact sample sums of `rects` through the kernels of (max_depth, rr_depth)
        (render/pixel_kernel.py): a `SampleSums`; `counts`, samples per pixel (a sample map)."""
        from magarro.render.pixel_kernel import render_sums

        return render_sums(self, rects, spp=spp, seed=seed, max_depth=max_depth, rr_depth=rr_depth,
                           weight=weight, counts=counts)

    def surface_masks(self, width: int, height: int) -> SurfaceMasks:
        """One camera ray through each pixel centre of a `width` x `height` grid over the image."""
        import drjit as dr
        import mitsuba as mi

        u = (np.arange(width) + 0.5) / width
        v = (np.arange(height) + 0.5) / height
        uu, vv = (a.ravel() for a in np.meshgrid(u, v))
        with self._lock:
            self._set_crop(Rectangle(0, 0, self.width, self.height))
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

    def path_counts(self, width: int, height: int, *, spp: int, max_depth: int, seed: int = 0,
                    reduce: str = "mean", rr_depth: int | None = None):
        """Ray-query counts per sample of each pixel of a `width` x `height` grid (see path_cost),
        roulette from `rr_depth` (None: the baseline's)."""
        from magarro.render.path_cost import path_counts

        if self.variant.startswith("scalar"):
            raise SceneError(f"{self.name}: path statistics need a vectorised variant, not {self.variant}")
        with self._lock:
            self._set_crop(Rectangle(0, 0, self.width, self.height))
            return path_counts(self._scene, self._sensor, width, height, spp=spp, max_depth=max_depth,
                               rr_depth=rr_depth or self.baseline.rr_depth, seed=seed,
                               reduce=reduce)

    def _hit_scalar(self, u: float, v: float) -> tuple[bool, bool]:
        import mitsuba as mi

        ray, _ = self._sensor.sample_ray(0.0, 0.5, mi.Point2f(u, v), mi.Point2f(0.5, 0.5))
        si = self._scene.ray_intersect(ray)
        if not si.is_valid():
            return True, False
        return False, bool(mi.has_flag(si.bsdf(ray).flags(), mi.BSDFFlags.Delta))

    def _set_crop(self, crop: Rectangle) -> None:
        self._params["film.crop_offset"] = [crop.x, crop.y]
        self._params["film.crop_size"] = [crop.width, crop.height]
        self._params.update()

    @property
    def mi_scene(self):
        """The Mitsuba scene (render through `whole_film()` so no crop is left set)."""
        return self._scene

    @property
    def filter_radius(self) -> float:
        return float(self._sensor.film().rfilter().radius())

    @contextlib.contextmanager
    def whole_film(self):
        """The scene's lock held, the film's crop the whole image (for the pixel kernel)."""
        with self._lock:
            self._set_crop(Rectangle(0, 0, self.width, self.height))
            yield self

    def integrator(self, max_depth: int, rr_depth: int):
        """The integrator to draw samples with: the scene's own object when (max_depth, rr_depth)
        are the scene's own, else one of the same type, with every other parameter and every
        wrapper (aov, moment) kept and only the depths of its path-tracing leaves changed. An
        integrator without a depth (e.g. `direct`) is returned as it is (`depth_applies` False)."""
        key = (int(max_depth), int(rr_depth))
        if key == self.own_depths and self._scene.integrator() is not None:
            return self._scene.integrator()
        if key not in self._integrators:
            import mitsuba as mi

            # No integrator in the scene: `path`, as mi.render would need one given.
            tree = self._tree or IntegratorNode(props=mi.Properties("path"))
            if not tree.rebuildable:
                raise SceneError(f"{self.name}: its integrator {self.integrator_description} nests "
                                 f"objects other than integrators ({', '.join(tree.foreign)}); "
                                 "render it with the scene's own depth")
            built, applied = integrator_with_depth(tree, *key)
            self.depth_applies = self.depth_applies and applied
            self._integrators[key] = built
        return self._integrators[key]


def load_scene(source: str | Path, *, width: int | None = None, height: int | None = None,
               baseline: Baseline | None = None, variant: str | None = None,
               options: dict | None = None, remap: dict[str, str] | None = None,
               confine_to: Path | None = None, params: dict[str, str] | None = None
               ) -> LoadedScene:
    """Load a built-in scene by name or a Mitsuba XML file by path.

    `width`/`height` override the image size, `baseline` the scene's own settings (built-ins:
    the paper's 8 bounces and 1024 spp; XML files: their integrator's depth and their sampler's
    count, read from the parsed plugins). `options` go to a built-in's builder (e.g.
    `light_scale`, `black` for the Cornell box). For XML files, `remap` replaces `filename`
    values before Mitsuba resolves them and `confine_to` refuses any file outside that folder
    (a render agent loading a scene package reads nothing but what the package shipped);
    `params` set the XML's `$name` parameters (a frame's `$frame`).

    Loading runs with at least two drjit threads: with one (one thread per agent), reading an
    EXR texture or environment map deadlocks inside Mitsuba, as EXR I/O does.
    """
    from magarro.render.image_io import drjit_threads_at_least

    chosen = select_variant(variant)
    text = str(source)
    with drjit_threads_at_least(2):
        if text in BUILTINS:
            scene = _load_builtin(text, width, height, baseline, chosen, dict(options or {}))
        elif options:
            raise SceneError(f"{text}: builder options apply only to built-in scenes "
                             f"({', '.join(BUILTINS)})")
        else:
            scene = _load_xml(Path(text), width, height, baseline, chosen, remap, confine_to,
                              params)
    check_emitters(scene)
    return scene


def _load_builtin(name, width, height, baseline, variant, options) -> LoadedScene:
    import mitsuba.parser as mp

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
    config = mp.ParserConfig(variant)
    state = mp.parse_dict(config, scene_dict)
    mp.transform_all(config, state)
    tree = integrator_tree_of(state)
    return LoadedScene(name=name, digest=digest, variant=variant, baseline=chosen,
                       mi_scene=mp.instantiate(config, state), integrator_tree=tree)


def _load_xml(path: Path, width, height, baseline, variant, remap, confine_to,
              params=None) -> LoadedScene:
    if not path.is_file():
        raise SceneError(f"{path}: no such scene file (and it is not a built-in scene: "
                         f"{', '.join(BUILTINS)})")
    try:
        with parse_xml(path, variant=variant, remap=remap, size=(width, height),
                       params=params) as parsed:
            if confine_to is not None:
                _confine(parsed, Path(confine_to).resolve())
            scene = parsed.instantiate()
    except XmlSceneError as error:
        raise SceneError(f"{path}: Mitsuba could not load it: {error}") from None
    if not scene.sensors():
        raise SceneError(f"{path}: the scene has no sensor (camera)")
    digest = hashlib.sha256()
    for file in (*parsed.xml_files, *(f.resolved for f in parsed.data_files)):
        digest.update(file.read_bytes())
    digest.update(json.dumps([width, height] + ([sorted(params.items())] if params else []))
                  .encode())
    tree = parsed.integrator
    own = depths_of(tree, scene.integrator())
    spp = max(1, int(scene.sensors()[0].sampler().sample_count()))
    chosen = baseline or Baseline(spp=spp, max_depth=own[0], rr_depth=own[1])
    return LoadedScene(name=path.name, digest=digest.hexdigest(), variant=variant, baseline=chosen,
                       mi_scene=scene, integrator_tree=tree, data_files=parsed.data_files,
                       xml_files=parsed.xml_files)


def _confine(parsed, folder: Path) -> None:
    for file in (*parsed.xml_files, *(f.resolved for f in parsed.data_files)):
        if folder not in file.parents:
            raise XmlSceneError(f"{file} lies outside the unpacked scene folder {folder}; "
                                "a scene package may read only the files it ships")


def check_emitters(scene: LoadedScene) -> None:
    """Refuses a scene with an emitter whose parameters hold NaN or Inf (radiance, intensity,
    an environment map's pixels): it would render NaN everywhere it reaches, so it is named
    before any render."""
    import mitsuba as mi

    for index, emitter in enumerate(scene._scene.emitters()):
        params = mi.traverse(emitter)
        for key in params.keys():
            try:
                values = np.asarray(params[key], dtype=np.float64)
            except (TypeError, ValueError):
                continue
            if values.size and not np.all(np.isfinite(values)):
                label = emitter.id() or f"#{index}"
                shape = emitter.get_shape() if hasattr(emitter, "get_shape") else None
                where = f" on shape {shape.id()}" if shape is not None and shape.id() else ""
                raise SceneError(f"{scene.name}: emitter {label} ({emitter.class_name()}{where}) "
                                 f"has a non-finite {key} (NaN or Inf); fix the scene before "
                                 "rendering it")
