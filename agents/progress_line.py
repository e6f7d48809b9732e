"""The progress line of `magarro render` on stderr: this process's phases, then the work's."""

from __future__ import annotations

import sys
import time


class ProgressLine:
    """The progress line on stderr: each phase with its elapsed time, rewritten in place on a
    terminal; elsewhere (a log, a pipe) one line per phase, so that logs stay readable."""

    def __init__(self, started: float, stream=None) -> None:
        self.started, self.stream = started, stream or sys.stderr
        self.tty = self.stream.isatty()
        self.last: str | None = None
        self.open = False           # a line is on the terminal without its newline

    def phase(self, name: str) -> None:
        """A phase of this process (before the work reaches the Master)."""
        self._show(name, f"{name:<20} {time.perf_counter() - self.started:6.1f}s")

    def work(self, status) -> None:
        """`status`: a `magarro.agents.client.Progress`."""
        self._show(status.phase, progress_text(status, time.perf_counter() - self.started))

    def end(self) -> None:
        if self.open:
            print(file=self.stream, flush=True)
            self.open = False

    def _show(self, key: str, text: str) -> None:
        if self.tty:
            print("\r" + text.ljust(79), end="", file=self.stream, flush=True)
            self.open = True
        elif key != self.last:
            print(text, file=self.stream, flush=True)
        self.last = key


def progress_text(status, wall: float) -> str:
    """One line: the phase and its elapsed time, the tasks done, the wall time, an ETA once
    tiles come back (`status` is a `magarro.agents.client.Progress`)."""
    width = 20
    done, total = status.done, status.total
    filled = int(width * done / total) if total else 0
    eta = f"ETA {status.phase_elapsed * (total - done) / done:4.0f}s" \
        if done and status.phase == "rendering" else ""
    if getattr(status, "waiting_for", ""):
        return (f"{status.phase:<10} {status.phase_elapsed:5.1f}s: {status.waiting_for}  "
                f"wall {wall:5.1f}s")
    return (f"{status.phase:<10} {status.phase_elapsed:5.1f}s [{'#' * filled}{'.' * (width - filled)}]"
            f" {done}/{total} tasks  wall {wall:5.1f}s  {eta}").rstrip()
