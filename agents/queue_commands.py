"""`magarro submit | status | cancel | pause | resume | retry`: the served farm's queue.

    magarro submit scene.xml --xmpp localhost:PORT --token-file farm/join-token --priority 5
    magarro submit anim.xml --frames 1-48 ...        # the XML's $frame takes 1, 2, ... 48
    magarro submit shot_%04d.xml --frames 1-48:2 ... # a numbered sequence of XML files
    magarro status [ID] [--watch] ...; magarro cancel ID ...

Each talks to the Master of a `magarro serve` farm through its magarro-farm ontology
(docs/ontology-farm.md). `submit` loads and checks the scene here first (every frame's file of
a sequence, the first frame of a `$frame` scene), as `magarro render` does, uploads one scene
package per frame and prints the work's id alone on stdout. The frames are written by the
Master as they complete, into the folder `status` names (`out_0001.exr`, `.png`, `.json`).
Exit status: 0, 1 (refused, failed, unreachable), 2 (bad arguments).
"""

from __future__ import annotations

import sys
import time
import uuid
from pathlib import Path

from magarro.agents.commands import scene_baseline

LEVELS = ("VS", "S", "N", "B", "VB")
ACTIONS = ("cancel", "pause", "resume", "retry")


def _connection_arguments(parser) -> None:
    parser.add_argument("--xmpp", metavar="HOST[:PORT]", required=True,
                        help="the served farm's XMPP server (`magarro serve` prints it)")
    parser.add_argument("--ams", help="the AMS's JID (default ams@HOST)")
    parser.add_argument("--ca-file", type=Path, help="the server's certificate (PEM)")
    parser.add_argument("--token", help="the farm's join token (prefer --token-file)")
    parser.add_argument("--token-file", type=Path, help="file holding the join token")


def register(subparsers) -> None:
    submit = subparsers.add_parser("submit", help="queue a work (or a frame range) on a "
                                   "served farm; prints its id")
    submit.add_argument("scene", help="built-in scene, Mitsuba XML file, or with --frames a "
                        "numbered sequence (shot_%%04d.xml)")
    _connection_arguments(submit)
    add_work_arguments(submit)
    submit.add_argument("--name", default="out", help="file name of the outputs (out_0001.exr"
                        " ...; default out)")
    submit.set_defaults(run=run_submit)

    status = subparsers.add_parser("status", help="the served farm's queue")
    status.add_argument("work_id", nargs="?", help="only this work")
    _connection_arguments(status)
    status.add_argument("--watch", action="store_true",
                        help="print it again on every change (subscribed) until every work "
                             "shown is finished")
    status.set_defaults(run=run_status)

    for action in ACTIONS:
        parser = subparsers.add_parser(action, help=f"{action} a work of the served farm")
        parser.add_argument("work_id")
        _connection_arguments(parser)
        parser.set_defaults(run=run_control, action=action)


def add_work_arguments(parser) -> None:
    """The queue's own options (also on `magarro render`, for `--detach`)."""
    parser.add_argument("--priority", type=int, default=0,
                        help="higher runs first (-1000..1000, default 0)")
    parser.add_argument("--frames", metavar="FIRST-LAST[:STEP]",
                        help="a frame range: the XML's $frame parameter, or the number in a "
                             "%%d sequence file name")
    if not any(a.dest == "level" for a in parser._actions):   # render has them already
        parser.add_argument("--width", type=int)
        parser.add_argument("--height", type=int)
        parser.add_argument("--spp", type=int, help="samples per pixel (default: the scene's)")
        parser.add_argument("--max-depth", type=int, help="path depth (default: the scene's)")
        parser.add_argument("--level", type=int, default=3, choices=(1, 2, 3))
        parser.add_argument("--tasks", type=int, default=16, help="about how many tasks")
        parser.add_argument("--opt", choices=LEVELS, default="N", help="optimisation level")
        parser.add_argument("--variant", help="Mitsuba variant of the agents")
        parser.add_argument("--asset-dir", type=Path, action="append", default=[],
                            help="another folder the scene may read files from")


def _run(coroutine_factory) -> int:
    from magarro.platform.launcher import _run_async

    return _run_async(coroutine_factory)


def _client(args):
    from magarro.agents.client import RenderClient
    from magarro.platform.admission import TOKEN_ENV
    from magarro.platform.credentials import read_token
    from magarro.platform.launcher import parse_xmpp_address
    from magarro.platform.xmpp_server import XmppEndpoint

    host, port = parse_xmpp_address(args.xmpp)
    if args.ca_file is not None and not args.ca_file.is_file():
        raise ValueError(f"--ca-file {args.ca_file}: no such file")
    endpoint = XmppEndpoint(domain=host, port=port, kind="external", certificate=args.ca_file)
    token = read_token(token=args.token, token_file=args.token_file, env=TOKEN_ENV)
    return RenderClient(endpoint, ams=args.ams, token=token)


def _fail(command: str, message: str, status: int = 1) -> int:
    print(f"magarro {command}: {message}", file=sys.stderr)
    return status


# -- submit ----------------------------------------------------------------------------------

def frame_sources(scene: str, frames: list[int] | None) -> list[tuple[str, dict | None]]:
    """What each frame loads: (scene file, $params). A name with `%` is a numbered sequence
    (`shot_%04d.xml` % frame); any other XML takes the frame as its `$frame` parameter."""
    from magarro.scenes import BUILTINS

    if frames is None:
        return [(scene, None)]
    if scene in BUILTINS:
        raise ValueError("--frames needs a Mitsuba XML scene with a $frame parameter or a "
                         f"numbered sequence (shot_%04d.xml), not the built-in {scene}")
    if "%" in scene:
        try:
            files = [scene % frame for frame in frames]
        except (TypeError, ValueError) as error:
            raise ValueError(f"{scene}: not a numbered file name ({error})") from None
        missing = [f for f in files if not Path(f).is_file()]
        if missing:
            raise ValueError(f"{len(missing)} frame file(s) of {scene} missing, first "
                             f"{missing[0]}")
        return [(f, None) for f in files]
    return [(scene, {"frame": str(frame)}) for frame in frames]


def run_submit(args) -> int:
    return _run(lambda: _submit(args))


async def _submit(args, *, command: str = "submit") -> int:
    import asyncio

    from magarro.agents.scene_package import ScenePackageError, pack_scene
    from magarro.ontology.farm import FrameRange, SubmitWork, WorkQueued, parse_frames
    from magarro.ontology.language import ContentError
    from magarro.ontology.rendering import Level, WorkRequest
    from magarro.render.scene import SceneError, load_scene
    from magarro.render.variant import VariantError

    try:
        frames: FrameRange | None = parse_frames(args.frames) if args.frames else None
        sources = frame_sources(str(args.scene), frames.frames() if frames else None)
        if not -1000 <= args.priority <= 1000:
            raise ValueError(f"--priority {args.priority}: from -1000 to 1000")
    except ValueError as error:
        return _fail(command, str(error), 2)
    try:
        # Checked here, before anything is queued: Mitsuba's own message for a bad scene.
        first, params = sources[0]
        loaded = await asyncio.to_thread(load_scene, first, width=args.width,
                                         height=args.height, variant=args.variant,
                                         params=params)
        baseline, _ = scene_baseline(loaded, spp=args.spp, max_depth=args.max_depth)
        packages = []
        for source, params in sources:
            packages.append(await asyncio.to_thread(
                pack_scene, source, width=args.width, height=args.height, baseline=baseline,
                asset_dirs=args.asset_dir, params=params))
    except (SceneError, ScenePackageError, VariantError, ValueError, OSError) as error:
        return _fail(command, str(error))
    from magarro.platform.launcher import PlatformError

    try:
        async with _client(args) as client:
            refs = [await client.store(p) for p in packages]
            work_id = "w-" + uuid.uuid4().hex[:16]
            name = getattr(args, "name", None) or (Path(args.output).stem
                                                   if getattr(args, "output", None) else "out")
            request = WorkRequest(work_id=work_id, scene=refs[0],
                                  scene_name=str(args.scene)[:4096], level=args.level,
                                  tasks=args.tasks, optimisation=Level(args.opt), spp=args.spp,
                                  max_depth=args.max_depth, variant=args.variant)
            submit = SubmitWork(request=request, priority=args.priority, frames=frames,
                                frame_scenes=tuple(refs) if frames else (), output_name=name)
            try:
                outcome = await client.submit(submit)
            except ContentError as error:
                return _fail(command, f"the work does not fit the ontology: {error}", 2)
    except (PlatformError, ValueError, OSError) as error:
        return _fail(command, str(error))
    if not outcome.ok or not isinstance(outcome.content, WorkQueued):
        return _fail(command, f"the Master did not queue it: {outcome.kind} "
                              f"{outcome.reason or outcome.content}")
    count = len(frames.frames()) if frames else 1
    print(f"work {outcome.content.work_id} queued: priority {args.priority}, {count} "
          f"frame(s); `magarro status {outcome.content.work_id}` follows it", file=sys.stderr)
    print(outcome.content.work_id, flush=True)
    return 0


# -- status ----------------------------------------------------------------------------------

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
    return _run(lambda: _status(args))


async def _status(args) -> int:
    import asyncio

    from magarro.agents.work_queue import FINAL
    from magarro.ontology.farm import QueueStatus
    from magarro.platform.launcher import PlatformError

    try:
        async with _client(args) as client:
            outcome = await client.queue_status(args.work_id)
            if not outcome.ok or not isinstance(outcome.content, QueueStatus):
                return _fail("status", f"the Master did not answer: {outcome.kind} "
                                       f"{outcome.reason}")
            if args.work_id and not outcome.content.works:
                return _fail("status", f"no work {args.work_id} in the queue")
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
        return _fail("status", str(error))
    return 0


# -- cancel | pause | resume | retry ---------------------------------------------------------

def run_control(args) -> int:
    return _run(lambda: _control(args))


async def _control(args) -> int:
    from magarro.ontology.farm import Done
    from magarro.platform.launcher import PlatformError

    try:
        async with _client(args) as client:
            outcome = await client.control(args.work_id, args.action)
    except (PlatformError, ValueError, OSError) as error:
        return _fail(args.action, str(error))
    if not outcome.ok or not isinstance(outcome.content, Done):
        return _fail(args.action, outcome.reason or f"{outcome.kind} {outcome.content}")
    print(f"work {args.work_id}: {outcome.content.state}", flush=True)
    return 0


def submit_detached(args) -> int:
    """`magarro render --xmpp ... --detach`: the render's work queued, its id printed."""
    if not args.xmpp:
        return _fail("render", "--detach needs --xmpp (a served farm keeps the queue)", 2)
    args.name = None
    return _run(lambda: _submit(args, command="render"))
