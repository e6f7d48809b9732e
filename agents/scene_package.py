"""A scene as one blob of the Model Repository: what a render agent fetches to load it.

The blob is a tar archive holding `manifest.json` and, for a user's Mitsuba XML scene, exactly
the files Mitsuba reads to load it, found by Mitsuba's own parser and file resolver
(`magarro.render.scene_xml`): the XML file, every `<include>`d file, and each `filename` of a
mesh, texture or environment map after `$param` defaults, searched in the scene's folder and its
`<path value=.../>` folders as Mitsuba searches them. Nothing else of its folder is shipped.

Rules, each named in the refusal it causes:
- *inside*: every file must lie inside the scene's folder, or inside a folder the user names as
  an asset folder (`--asset-dir`); anything else (an absolute path, `../`, a `$param` default
  pointing elsewhere) is refused, so a scene never makes the user's machine ship, or an agent's
  machine read, a file nobody chose to share;
- *exists*: a file Mitsuba would not find is refused with the search list;
- *size*: the scene and its files stay under MAX_BUNDLE_BYTES.

Files keep their layout relative to the common folder of the scene and its asset folders, so
relative `<include>`s and `<path>`s work unchanged; every `filename` value is also mapped to
its shipped copy (`remap`), and the agent loads only files inside the unpacked folder.

A built-in scene is its builder's name and arguments: every agent builds the same scene from
them (the high-polygon mesh of `hetero` is procedural and deterministic), so nothing big is
shipped.

    data = pack_scene("hetero", width=128, height=96, baseline=Baseline(spp=64, max_depth=8))
    loaded = unpack_scene(data, folder)     # -> magarro.render.scene.LoadedScene

The SHA-256 of the blob is the scene's identity in the Repository; `LoadedScene.digest` (what
tile specs carry) is computed by the render core from the same inputs.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import shutil
import tarfile
import tempfile
from dataclasses import dataclass
from pathlib import Path

from magarro.scenes import BUILTINS, Baseline

MANIFEST = "manifest.json"
UNPACKED = ".unpacked"      # holds the package's SHA-256 once every file is in place
MAX_BUNDLE_BYTES = 512 * 1024 * 1024
FORMAT = 1


class ScenePackageError(ValueError):
    """A scene that cannot be packed, or a blob that is not a scene package."""


def pack_scene(source: str | Path, *, width: int | None = None, height: int | None = None,
               baseline: Baseline | None = None, options: dict | None = None,
               asset_dirs: tuple[Path, ...] | list[Path] = (),
               params: dict[str, str] | None = None) -> bytes:
    """The scene package of a built-in scene (by name) or of a Mitsuba XML file (by path).
    `params`: the XML's `$name` parameters (a frame's `$frame`), kept in the manifest and
    given to Mitsuba's parser wherever the package is loaded."""
    manifest: dict = {"format": FORMAT, "width": width, "height": height,
                      "baseline": _baseline_dict(baseline), "options": dict(options or {})}
    if params:
        manifest["params"] = {str(k): str(v) for k, v in params.items()}
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w") as tar:
        text = str(source)
        if text in BUILTINS:
            manifest.update(kind="builtin", name=text)
        else:
            path = Path(text)
            if not path.is_file():
                raise ScenePackageError(f"{path}: no such scene file (built-ins: {', '.join(BUILTINS)})")
            shipped = scene_files(path, asset_dirs=asset_dirs, params=params)
            root = Path(os.path.commonpath([str(f.resolved.parent) for f in shipped]))
            total = 0
            for file in sorted({f.resolved for f in shipped}):
                total += file.stat().st_size
                if total > MAX_BUNDLE_BYTES:
                    raise ScenePackageError(f"{path}: the scene and its files exceed "
                                            f"{MAX_BUNDLE_BYTES >> 20} MiB (rule: size)")
                tar.add(file, arcname=f"files/{file.relative_to(root).as_posix()}", recursive=False)
            remap = {f.value: f.resolved.relative_to(root).as_posix() for f in shipped if f.value}
            manifest.update(kind="xml", name=path.resolve().relative_to(root).as_posix(),
                            remap=remap)
        _add_bytes(tar, MANIFEST, json.dumps(manifest, sort_keys=True).encode())
    return buffer.getvalue()


@dataclass(frozen=True)
class ShippedFile:
    """A file of the package: the `filename` value that names it ("" for XML files)."""

    value: str
    resolved: Path


def scene_files(xml_path: Path, *, asset_dirs=(), params=None) -> list[ShippedFile]:
    """What Mitsuba reads to load `xml_path` (see the module docstring), each checked against
    the rules *inside* and *exists*; a ScenePackageError names the file, where it is referenced
    and the rule."""
    from magarro.render.scene_xml import XmlSceneError, parse_xml
    from magarro.render.variant import select_variant

    xml_path = Path(xml_path).resolve()
    allowed = [xml_path.parent, *(Path(a).resolve() for a in asset_dirs)]
    for folder in allowed[1:]:
        if not folder.is_dir():
            raise ScenePackageError(f"--asset-dir {folder}: no such folder")
    try:
        with parse_xml(xml_path, variant=select_variant(None), params=params) as parsed:
            shipped = [ShippedFile("", f) for f in parsed.xml_files]
            shipped += [ShippedFile(f.value, f.resolved) for f in parsed.data_files]
            where = {f.resolved: f"{f.location}, {f.plugin} filename \"{f.value}\""
                     for f in parsed.data_files}
    except XmlSceneError as error:
        raise ScenePackageError(f"{xml_path}: Mitsuba could not parse it: {error}") from None
    for file in shipped:
        if not any(folder == file.resolved.parent or folder in file.resolved.parents
                   for folder in allowed):
            named = where.get(file.resolved, "an <include>")
            raise ScenePackageError(
                f"{xml_path}: {file.resolved} ({named}) lies outside the scene's folder "
                f"{xml_path.parent} (rule: inside: a scene ships only files inside its folder; "
                "keep the file beside the scene or name its folder with --asset-dir)")
    return shipped


def referenced_files(xml_path: Path, *, asset_dirs=()) -> list[Path]:
    """The files a package of `xml_path` ships (sorted)."""
    return sorted({f.resolved for f in scene_files(xml_path, asset_dirs=asset_dirs)})


def read_manifest(data: bytes) -> dict:
    try:
        with tarfile.open(fileobj=io.BytesIO(data), mode="r") as tar:
            member = tar.extractfile(MANIFEST)
            if member is None:
                raise KeyError(MANIFEST)
            manifest = json.loads(member.read())
    except (tarfile.TarError, KeyError, json.JSONDecodeError, UnicodeDecodeError) as error:
        raise ScenePackageError(f"not a scene package: {error}") from None
    if manifest.get("format") != FORMAT or manifest.get("kind") not in {"builtin", "xml"}:
        raise ScenePackageError(f"unknown scene package format: {manifest.get('format')!r} "
                                f"{manifest.get('kind')!r}")
    return manifest


def unpack_scene(data: bytes, folder: Path | None = None, *, variant: str | None = None):
    """Load the packaged scene. XML scenes are unpacked into `folder` (default: the cache's
    folder of this package's SHA-256, `magarro.render.cache.scene_folder`) once: a folder
    already unpacked from the same bytes is reused, and unpacking goes through a temporary
    sibling renamed into place, so processes sharing the cache never see half a scene.
    Blocking: call it from a worker thread. Raises ScenePackageError or SceneError."""
    from magarro.render.scene import load_scene

    manifest = read_manifest(data)
    baseline = Baseline(**manifest["baseline"]) if manifest.get("baseline") else None
    size = {"width": manifest.get("width"), "height": manifest.get("height")}
    if manifest["kind"] == "builtin":
        return load_scene(manifest["name"], **size, baseline=baseline, variant=variant,
                          options=manifest.get("options") or None)
    files = _unpacked(data, folder) / "files"
    remap = {value: str(files / rel) for value, rel in (manifest.get("remap") or {}).items()}
    return load_scene(files / manifest["name"], **size, baseline=baseline, variant=variant,
                      remap=remap, confine_to=files, params=manifest.get("params") or None)


def _unpacked(data: bytes, folder: Path | None) -> Path:
    from magarro.render.cache import scene_folder, touch

    sha256 = hashlib.sha256(data).hexdigest()
    folder = Path(folder or scene_folder(sha256)).resolve()
    marker = folder / UNPACKED
    if marker.is_file() and marker.read_text() == sha256:
        touch(folder)
        return folder
    folder.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{folder.name[:16]}-", dir=folder.parent))
    try:
        with tarfile.open(fileobj=io.BytesIO(data), mode="r") as tar:
            members = [m for m in tar.getmembers() if m.name.startswith("files/") and m.isfile()]
            tar.extractall(staging, members=members, filter="data")
        (staging / UNPACKED).write_text(sha256)
        if marker.is_file() and marker.read_text() == sha256:
            # Another process (an agent's prepare-scene beside the Analyst) finished first: its
            # folder is in use, removing it made the other's load fail (`.unpacked` missing).
            touch(folder)
            return folder
        if folder.exists():     # another package's files, or a half-unpacked older folder
            shutil.rmtree(folder, ignore_errors=True)
        try:
            staging.rename(folder)
        except OSError:         # another process renamed its copy first: use that one
            if not (marker.is_file() and marker.read_text() == sha256):
                raise
    except (tarfile.TarError, OSError) as error:
        raise ScenePackageError(f"cannot unpack the scene into {folder}: {error}") from None
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return folder


def _baseline_dict(baseline: Baseline | None) -> dict | None:
    if baseline is None:
        return None
    return {"spp": baseline.spp, "max_depth": baseline.max_depth, "rr_depth": baseline.rr_depth}


def _add_bytes(tar: tarfile.TarFile, name: str, payload: bytes) -> None:
    info = tarfile.TarInfo(name)
    info.size = len(payload)
    tar.addfile(info, io.BytesIO(payload))
