"""`magarro status [ID] --xmpp HOST:PORT ... [--watch]`: the served farm's queue.

One line per work (state, priority, tasks done, frames done, what it waits for), one per frame
of works with frames, one per render agent. `--watch` subscribes to the Master's queue and
prints it again on every change until every work shown is finished.
"""

from __future__ import annotations

import time

from magarro.agents.commands.farm_connection import (
    connection_arguments, fail, farm_client, run_async,
)


def register(subparsers) -> None:
    status = subparsers.add_parser("status", help="the served farm's queue")
    status.add_argument("work_id", nargs="?", help="only this work")
    connection_arguments(status)
    status.add_argument("--watch", action="store_true",
                        help="print it again on every change (subscribed) until every work "
                             "shown is finished")
    status.set_defaults(run=run_status)


def status_text(status) -> str:
    """The queue as a table: one line per work, one per frame of works with frames."""
    lines = [f"{'work':<20} {'state':<9} {'prio':>4} {'tasks':>9} {'frames':>8}  waiting for"]
    for w in status.works:
        done = sum(1 for f in w.frames if f.state.value == "done")
        lines.append(f"{w.work_id:<20} {w.state.value:<9} {w.priority:>4} "
                     f"{w.tasks_done:>4}/{w.tasks_total:<4} {done:>3}/{len(w.frames):<4}  "
                     f"{w.waiting_for or w.reason}".rstrip())
        if len(w.frames) > 1 or w.output:
            states = " ".join(f"{f.frame}:{f.state.value}" for f in w.frames[:32])
            lines.append(f"    frames {states}{' ...' if len(w.frames) > 32 else ''}; "
                         f"output {w.output}")
    for a in status.agents:
        lines.append(f"agent {a.name}: {a.state}{' ' + a.work_id if a.work_id else ''}, "
                     f"V_cp {a.vcp:.3g}, credits {a.credits:+.2f}, failures {a.failures}")
    return "\n".join(lines)


def run_status(args) -> int:
    return run_async(lambda: _status(args))


async def _status(args) -> int:
    import asyncio

    from magarro.agents.work_queue import FINAL
    from magarro.ontology.farm import QueueStatus
    from magarro.platform.launcher import PlatformError

    try:
        async with farm_client(args) as client:
            outcome = await client.queue_status(args.work_id)
            if not outcome.ok or not isinstance(outcome.content, QueueStatus):
                return fail("status", f"the Master did not answer: {outcome.kind} "
                                       f"{outcome.reason}")
            if args.work_id and not outcome.content.works:
                return fail("status", f"no work {args.work_id} in the queue")
            print(status_text(outcome.content), flush=True)
            if not args.watch:
                return 0
            finished = asyncio.get_running_loop().create_future()

            def show(status) -> None:
                if not isinstance(status, QueueStatus):
                    return
                print(f"-- {time.strftime('%H:%M:%S')}\n{status_text(status)}", flush=True)
                if status.works and all(w.state in FINAL for w in status.works) \
                        and not finished.done():
                    finished.set_result(None)

            if outcome.content.works and all(w.state in FINAL for w in outcome.content.works):
                return 0
            handle = await client.watch_queue(show, args.work_id)
            try:
                await finished
            finally:
                await handle.cancel()
    except (PlatformError, ValueError, OSError) as error:
        return fail("status", str(error))
    return 0
