"""Children that die with their parent: the kernel's parent-death signal (Linux `prctl`).

    subprocess.Popen(command, start_new_session=True, preexec_fn=die_with_parent())

A child in its own session (so that it can be stopped by process group) no longer gets the
terminal's signals, and a parent killed with SIGKILL runs no clean-up: its XMPP server and agent
processes ran on for ever (issue 11, 10). With `PR_SET_PDEATHSIG` the kernel sends the child
SIGTERM when its parent ends, however it ends. Two details: the signal follows the *thread* that
forked, so start children from a thread that lives as long as they should (the event loop's, or
the default executor's, whose threads live until the loop closes); and a parent that died before
the `prctl` call is caught by comparing the parent pid.

Elsewhere than Linux this is a no-op: children then live on as before.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys

PR_SET_PDEATHSIG = 1


def die_with_parent(sig: int = signal.SIGTERM):
    """A `preexec_fn` that asks the kernel for `sig` when the parent process ends."""
    parent = os.getpid()
    if not sys.platform.startswith("linux"):
        return None
    libc = ctypes.CDLL(None, use_errno=True)

    def preexec() -> None:
        libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0)
        if os.getppid() != parent:  # the parent is already gone
            os.kill(os.getpid(), sig)

    return preexec
