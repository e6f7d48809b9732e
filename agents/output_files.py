"""Files written all or nothing: each to a temporary file beside it, then renamed over it.

`write_files({path: bytes})` writes every file to `.<name>.<random>.part` in its folder, flushes
it to disk, and only when all are written renames each over its target (`os.replace`, atomic on
one file system). A full disk or a read-only folder is one `OutputError` naming the file and
the reason, and leaves no partial file behind: either the earlier version of each file, or none.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


class OutputError(OSError):
    """A file that could not be written; the message names it and why."""


def write_files(files: dict[Path, bytes]) -> None:
    parts: list[tuple[str, Path]] = []
    try:
        for path, data in files.items():
            path = Path(path)
            fd, part = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".part")
            parts.append((part, path))
            with os.fdopen(fd, "wb") as handle:
                handle.write(data)
                handle.flush()
                os.fsync(handle.fileno())
    except OSError as error:
        for part, _ in parts:
            Path(part).unlink(missing_ok=True)
        raise OutputError(f"cannot write {path}: {error.strerror or error}") from None
    for part, path in parts:
        os.replace(part, path)


def write_file(path: Path, data: bytes) -> None:
    write_files({Path(path): data})
