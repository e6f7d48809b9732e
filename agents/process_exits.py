"""A child process's exit as an event of the event loop: its pidfd becomes readable when it exits.

    with ExitWatch(processes) as watch:          # [(name, subprocess.Popen), ...]
        await asyncio.wait({watch.first, ...})   # (name, process) of the first one to exit

Linux's pidfd (`os.pidfd_open`, kernel 5.3) is read by the loop's selector, so nothing polls
`process.poll()` on a timer. Where there is no pidfd (another OS), each process is waited for by
`Popen.wait` in a worker thread, which returns when the process exits (still no timer).
"""

from __future__ import annotations

import asyncio
import os
import subprocess
from collections.abc import Iterable

__all__ = ["ExitWatch", "wait_exit"]


class ExitWatch:
    def __init__(self, processes: Iterable[tuple[str, subprocess.Popen]]) -> None:
        self.processes = list(processes)
        self.first: asyncio.Future = asyncio.get_running_loop().create_future()
        self.exited: dict[str, subprocess.Popen] = {}
        self._fds: dict[str, int] = {}
        self._threads: list[asyncio.Future] = []

    def __enter__(self) -> ExitWatch:
        loop = asyncio.get_running_loop()
        for name, process in self.processes:
            if process.returncode is not None:
                self._exit(name, process)
                continue
            if not hasattr(os, "pidfd_open"):
                waiter = loop.run_in_executor(None, process.wait)
                waiter.add_done_callback(lambda _, n=name, p=process: self._exit(n, p))
                self._threads.append(waiter)
                continue
            try:
                fd = os.pidfd_open(process.pid)
            except ProcessLookupError:   # reaped already
                self._exit(name, process)
                continue
            self._fds[name] = fd
            loop.add_reader(fd, self._exit, name, process)
        return self

    def __exit__(self, *exc) -> None:
        for name in list(self._fds):
            self._forget(name)
        if not self.first.done():
            self.first.cancel()

    def _forget(self, name: str) -> None:
        fd = self._fds.pop(name, None)
        if fd is not None:   # readable for ever once the process exited: stop watching it
            asyncio.get_running_loop().remove_reader(fd)
            os.close(fd)

    def _exit(self, name: str, process: subprocess.Popen) -> None:
        self._forget(name)
        if name in self.exited:
            return
        process.poll()   # reaps it: returncode is set
        self.exited[name] = process
        if not self.first.done():
            self.first.set_result((name, process))


async def wait_exit(process: subprocess.Popen, timeout: float) -> bool:
    """Whether `process` exited within `timeout` seconds (woken by its exit, not a timer)."""
    with ExitWatch([("", process)]) as watch:
        try:
            await asyncio.wait_for(asyncio.shield(watch.first), timeout)
        except TimeoutError:
            return process.poll() is not None
    return True
