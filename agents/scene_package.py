"""A scene as one blob of the Model Repository: what a render agent fetches to load it.

The blob is a tar archive holding `manifest.json` and, for a user's Mitsuba XML scene, the XML
file with the files it references by relative path (`<string name="filename" .../>` of meshes
and textures, `<include filename=.../>`, followed recursively): nothing else of its folder is
shipped. A built-in
scene is its builder's name and arguments: every agent builds the same scene from them (the
high-polygon mesh of `hetero` is procedural and deterministic), so nothing big is shipped.

    data = pack_scene("hetero", width=128, height=96, baseline=Baseline(spp=64, max_depth=8))
    loaded = unpack_scene(data, folder)     # -> magarro.render.scene.LoadedScene

The SHA-256 of the blob is the scene's identity in the Repository; `LoadedScene.digest` (what
tile specs carry) is computed by the render core from the same inputs.
"""

from __future__ import annotations

import io
import json
import tarfile
from pathlib import Path

from magarro.scenes import BUILTINS, Baseline

MANIFEST = "manifest.json"
MAX_BUNDLE_BYTES = 512 * 1024 * 1024
FORMAT = 1


class ScenePackageError(ValueError):
    """A scene that cannot be packed, or a blob that is not a scene package."""


def pack_scene(source: str | Path, *, width: int | None = None, height: int | None = None,
               baseline: Baseline | None = None, options: dict | None = None) -> bytes:
    """The scene package of a built-in scene (by name) or of a Mitsuba XML file (by path)."""
    manifest: dict = {"format": FORMAT, "width": width, "height": height,
                      "baseline": _baseline_dict(baseline), "options": dict(options or {})}
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w") as tar:
        text = str(source)
        if text in BUILTINS:
            manifest.update(kind="builtin", name=text)
        else:
            path = Path(text)
            if not path.is_file():
                raise ScenePackageError(f"{path}: no such scene file (built-ins: {', '.join(BUILTINS)})")
            folder = path.resolve().parent
            total = 0
            for file in referenced_files(path):
                total += file.stat().st_size
                if total > MAX_BUNDLE_BYTES:
                    raise ScenePackageError(f"{path}: the scene and its files exceed "
                                            f"{MAX_BUNDLE_BYTES >> 20} MiB")
                tar.add(file, arcname=f"files/{file.relative_to(folder).as_posix()}", recursive=False)
            manifest.update(kind="xml", name=path.name)
        _add_bytes(tar, MANIFEST, json.dumps(manifest, sort_keys=True).encode())
    return buffer.getvalue()


def referenced_files(xml_path: Path) -> list[Path]:
    """The XML file and every file it references by a relative path inside its folder (meshes,
    textures, included XML, recursively). A reference that is missing, absolute or outside the
    folder is a ScenePackageError naming it; a file that is not XML is a ScenePackageError too."""
    import xml.etree.ElementTree as ET

    root_folder = xml_path.resolve().parent
    found: list[Path] = []
    pending = [xml_path.resolve()]
    while pending:
        current = pending.pop()
        if current in found:
            continue
        found.append(current)
        if current.suffix.lower() != ".xml":
            continue
        try:
            tree = ET.parse(current)
        except ET.ParseError as error:
            raise ScenePackageError(f"{current}: not a Mitsuba XML scene: {error}") from None
        for element in tree.iter():
            name = element.get("filename") if element.tag == "include" else (
                element.get("value") if element.tag == "string" and element.get("name") == "filename"
                else None)
            if not name or "$" in name:   # "$name" is a parameter the user passes to Mitsuba
                continue
            target = (current.parent / name).resolve()
            if Path(name).is_absolute() or root_folder not in target.parents:
                raise ScenePackageError(f"{current}: {name} lies outside the scene's folder "
                                        f"{root_folder}; keep referenced files beside the scene")
            if not target.is_file():
                raise ScenePackageError(f"{current}: references {name}, which does not exist")
            pending.append(target)
    return sorted(found)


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


def unpack_scene(data: bytes, folder: Path, *, variant: str | None = None):
    """Load the packaged scene (XML files are unpacked into `folder`). Blocking: call it from a
    worker thread. Raises ScenePackageError or magarro.render.scene.SceneError."""
    from magarro.render.scene import load_scene

    manifest = read_manifest(data)
    baseline = Baseline(**manifest["baseline"]) if manifest.get("baseline") else None
    size = {"width": manifest.get("width"), "height": manifest.get("height")}
    if manifest["kind"] == "builtin":
        return load_scene(manifest["name"], **size, baseline=baseline, variant=variant,
                          options=manifest.get("options") or None)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    with tarfile.open(fileobj=io.BytesIO(data), mode="r") as tar:
        members = [m for m in tar.getmembers() if m.name.startswith("files/") and m.isfile()]
        tar.extractall(folder, members=members, filter="data")
    return load_scene(folder / "files" / manifest["name"], **size, baseline=baseline, variant=variant)


def _baseline_dict(baseline: Baseline | None) -> dict | None:
    if baseline is None:
        return None
    return {"spp": baseline.spp, "max_depth": baseline.max_depth, "rr_depth": baseline.rr_depth}


def _add_bytes(tar: tarfile.TarFile, name: str, payload: bytes) -> None:
    info = tarfile.TarInfo(name)
    info.size = len(payload)
    tar.addfile(info, io.BytesIO(payload))
