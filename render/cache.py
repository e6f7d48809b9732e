"""The one cache folder: every file MAgarRO keeps between runs, or needs only during one.

    MAGARRO_CACHE_DIR (default: the system temp folder's `magarro-cache`)
      references/        reference renders (.npy), named by scene digest and settings
      scenes/<sha256>/   unpacked scene packages, by the package's SHA-256: the Analyst and every
                         render agent of this machine unpack a scene once and reuse it
      benchmark-*.json   each agent set-up's benchmark result
      runs/<name>/       temporary folders of one run (a farm's blob store when no --state is
                         given), removed when the run ends

Entries are reused by content digest and touched when reused, so their modification time is
their last use; `magarro cache clean` removes the least recently used until what is left is
younger than `--max-age` and smaller than `--max-size` (`choose_removals`, a pure policy).
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ENV = "MAGARRO_CACHE_DIR"
KINDS = ("references", "scenes", "runs")


def cache_root(cache_dir: Path | str | None = None) -> Path:
    return Path(cache_dir or os.environ.get(ENV) or Path(tempfile.gettempdir()) / "magarro-cache")


def scene_folder(sha256: str, cache_dir: Path | None = None) -> Path:
    """Where the scene package with this SHA-256 is unpacked (shared by every process)."""
    if len(sha256) != 64 or any(c not in "0123456789abcdef" for c in sha256):
        raise ValueError(f"not a SHA-256 hex digest: {sha256!r}")
    return cache_root(cache_dir) / "scenes" / sha256


def run_folder(prefix: str, cache_dir: Path | None = None) -> Path:
    """A new temporary folder for one run; the caller removes it (`shutil.rmtree`) at the end."""
    parent = cache_root(cache_dir) / "runs"
    parent.mkdir(parents=True, exist_ok=True)
    return Path(tempfile.mkdtemp(prefix=f"{prefix}-", dir=parent))


def touch(path: Path) -> None:
    """Marks a reused entry as used now (its modification time is its last use)."""
    try:
        os.utime(path)
    except OSError:
        pass


@dataclass(frozen=True)
class Entry:
    path: Path
    bytes: int
    last_use: float     # seconds since the epoch


def entries(cache_dir: Path | None = None) -> list[Entry]:
    """Every removable entry: each file or folder directly under references/, scenes/ and runs/,
    and the files at the root (benchmark results)."""
    root = cache_root(cache_dir)
    found = []
    if not root.is_dir():
        return found
    candidates = [p for p in root.iterdir() if p.is_file()]
    for kind in KINDS:
        if (root / kind).is_dir():
            candidates += list((root / kind).iterdir())
    for path in candidates:
        try:
            found.append(Entry(path=path, bytes=_size(path), last_use=path.stat().st_mtime))
        except OSError:
            continue        # removed meanwhile by another process
    return found


def choose_removals(found: list[Entry], *, now: float, max_age_s: float | None,
                    max_bytes: int | None) -> list[Entry]:
    """The entries to remove: every one last used more than `max_age_s` ago, then the least
    recently used until the rest fit in `max_bytes`. None leaves a limit out."""
    ordered = sorted(found, key=lambda e: e.last_use)
    remove = [e for e in ordered if max_age_s is not None and now - e.last_use > max_age_s]
    kept = [e for e in ordered if e not in remove]
    if max_bytes is not None:
        total = sum(e.bytes for e in kept)
        for entry in list(kept):
            if total <= max_bytes:
                break
            remove.append(entry)
            kept.remove(entry)
            total -= entry.bytes
    return remove


def clean(*, max_age_s: float | None, max_bytes: int | None, cache_dir: Path | None = None,
          dry_run: bool = False) -> tuple[list[Entry], int]:
    """Removes what `choose_removals` picks; (removed entries, bytes kept)."""
    found = entries(cache_dir)
    remove = choose_removals(found, now=time.time(), max_age_s=max_age_s, max_bytes=max_bytes)
    if not dry_run:
        for entry in remove:
            if entry.path.is_dir():
                shutil.rmtree(entry.path, ignore_errors=True)
            else:
                entry.path.unlink(missing_ok=True)
    kept = sum(e.bytes for e in found) - sum(e.bytes for e in remove)
    return remove, kept


def _size(path: Path) -> int:
    if path.is_file():
        return path.stat().st_size
    total = 0
    for folder, _, files in os.walk(path):
        for name in files:
            try:
                total += (Path(folder) / name).stat().st_size
            except OSError:
                pass
    return total
