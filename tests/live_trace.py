"""What a trace check may report on the trace of a farm that is still running."""

from __future__ import annotations

from magarro.platform.trace_check import ViolationKind


def live_farm_violations(check_stdout: str) -> list[str]:
    """The violations `magarro trace check` printed, less the one a running farm must leave:
    the Master's fipa-subscribe to the DF (agents/render_directory.py), open until it stops."""
    violations = [line for line in check_stdout.splitlines()
                  if line.split(":", 1)[0] in {k.value for k in ViolationKind}]
    subscription = [line for line in violations if line.startswith("never-closed")
                    and " inform df@" in line and "left in state SUBSCRIBED" in line]
    return [line for line in violations if line not in subscription[:1]]
