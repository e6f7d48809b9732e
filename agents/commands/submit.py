"""`magarro submit SCENE --xmpp HOST:PORT ...`: queue a work (or a frame range) on a served farm.

    magarro submit scene.xml --xmpp localhost:PORT --token-file farm/join-token --priority 5
    magarro submit anim.xml --frames 1-48 ...        # the XML's $frame takes 1, 2, ... 48
    magarro submit shot_%04d.xml --frames 1-48:2 ... # a numbered sequence of XML files
    magarro submit scene.xml --require-tag gpu ...    # only agents started with --tag gpu

It loads and checks the scene here first (every frame's file of a sequence, the first frame of a
`$frame` scene), as `magarro render` does, uploads one scene package per frame and prints the
work's id alone on stdout. `--require-tag` (repeatable) and `--require-variant` go with the
work's request: the Master offers its tasks only to agents that advertise them, and until one
joins the queue says what it waits for ("no agent with tag gpu"). The frames are written by the Master as they complete, into the
folder `magarro status` names (`out_0001.exr`, `.png`, `.json`). `magarro render --xmpp ...
--detach` queues its work the same way (`submit_detached`).
"""

from __future__ import annotations

import sys
import uuid
from pathlib import Path

from magarro.agents.commands.farm_connection import (
    connection_arguments, fail, farm_client, run_async,
)
from magarro.agents.work_settings import LEVELS, requirement_of, scene_baseline


def register(subparsers) -> None:
    submit = subparsers.add_parser("submit", help="queue a work (or a frame range) on a "
                                   "served farm; prints its id")
    submit.add_argument("scene", help="built-in scene, Mitsuba XML file, or with --frames a "
                        "numbered sequence (shot_%%04d.xml)")
    connection_arguments(submit)
    add_work_arguments(submit)
    submit.add_argument("--name", default="out", help="file name of the outputs (out_0001.exr"
                        " ...; default out)")
    submit.set_defaults(run=run_submit)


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
        from magarro.agents.commands.agent import tag
        from magarro.agents.commands.render import backend

        parser.add_argument("--require-tag", action="append", default=[], type=tag,
                            metavar="TAG", help="only agents advertising this tag render the "
                            "work (repeatable; `magarro agent --tag TAG`); it waits for one")
        parser.add_argument("--require-variant", type=backend, metavar="VARIANT",
                            help="only agents running this variant render the work: a backend "
                                 "(llvm, scalar, cuda) or a full name (llvm_ad_rgb)")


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
    return run_async(lambda: _submit(args))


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
        return fail(command, str(error), 2)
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
        return fail(command, str(error))
    from magarro.platform.launcher import PlatformError

    try:
        async with farm_client(args) as client:
            refs = [await client.store(p) for p in packages]
            work_id = "w-" + uuid.uuid4().hex[:16]
            name = getattr(args, "name", None) or (Path(args.output).stem
                                                   if getattr(args, "output", None) else "out")
            request = WorkRequest(work_id=work_id, scene=refs[0],
                                  scene_name=str(args.scene)[:4096], level=args.level,
                                  tasks=args.tasks, optimisation=Level(args.opt), spp=args.spp,
                                  max_depth=args.max_depth, variant=args.variant,
                                  requires=requirement_of(args))
            submit = SubmitWork(request=request, priority=args.priority, frames=frames,
                                frame_scenes=tuple(refs) if frames else (), output_name=name)
            try:
                outcome = await client.submit(submit)
            except ContentError as error:
                return fail(command, f"the work does not fit the ontology: {error}", 2)
    except (PlatformError, ValueError, OSError) as error:
        return fail(command, str(error))
    if not outcome.ok or not isinstance(outcome.content, WorkQueued):
        return fail(command, f"the Master did not queue it: {outcome.kind} "
                              f"{outcome.reason or outcome.content}")
    count = len(frames.frames()) if frames else 1
    print(f"work {outcome.content.work_id} queued: priority {args.priority}, {count} "
          f"frame(s); `magarro status {outcome.content.work_id}` follows it", file=sys.stderr)
    print(outcome.content.work_id, flush=True)
    return 0


def submit_detached(args) -> int:
    """`magarro render --xmpp ... --detach`: the render's work queued, its id printed."""
    if not args.xmpp:
        return fail("render", "--detach needs --xmpp (a served farm keeps the queue)", 2)
    args.name = None
    return run_async(lambda: _submit(args, command="render"))
