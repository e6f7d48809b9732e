"""One process owns a `--state` folder at a time (issue 11, 8).

`StateLock(folder).acquire()` takes an exclusive `flock` on `FOLDER/lock` and writes the owner
(pid, command, start time) into it; a second process gets `StateLocked` naming that owner, at
once, instead of sharing the Blackboard and the saved analyses (two farms on one state poisoned
a work id for good). The kernel drops the lock when the process ends, however it ends (SIGKILL
included), so a stale lock file never blocks the next run.
"""

from __future__ import annotations

import fcntl
import os
import sys
import time
from pathlib import Path

LOCK_NAME = "lock"


class StateLocked(RuntimeError):
    """The folder is owned by another process; the message names it."""


class StateLock:
    def __init__(self, folder: Path | str) -> None:
        self.folder = Path(folder)
        self.path = self.folder / LOCK_NAME
        self._fd: int | None = None

    def acquire(self) -> StateLock:
        self.folder.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o600)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            owner = os.pread(fd, 4096, 0).decode(errors="replace").strip() or "another process"
            os.close(fd)
            raise StateLocked(f"the state folder {self.folder} is in use by {owner}; stop it "
                              "first, or give this run another --state") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()} ({' '.join(sys.argv[:3])[:200]}) since "
                      f"{time.strftime('%Y-%m-%d %H:%M:%S')}\n".encode(), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the descriptor drops the flock
            self._fd = None

    def __enter__(self) -> StateLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()
