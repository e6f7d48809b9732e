"""`magarro render` through the agents: a farm started for the work, or the one at `--xmpp`.

It starts a render farm (`magarro.agents.farm`: embedded XMPP server, AMS, DF, Repository,
Blackboard, Analyst, Master, and `--agents` render agent processes), or joins an existing
platform (`--xmpp`), sends the work to the Master and waits, with a progress line. Next to
OUT.png it writes OUT.exr (linear), OUT.json (the report: phases, per task its agent, C, Nd, S,
chosen Rl, Ls, Ibs, T_est and T_real, error against the reference next to the run time, what
was left out), OUT.txt (the same, readable) and OUT.trace.jsonl (every ACL message). The
images, then the report, are written all or nothing (`magarro.agents.output_files`).
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import time
from pathlib import Path

from magarro.agents.progress_line import ProgressLine
from magarro.agents.render_summary import baseline_report, summary_text
from magarro.agents.work_settings import requirement_of, scene_baseline, work_id_of


def blob_failure(what: str, error) -> str:
    """One line for a `BlobError` of the farm's Repository, whose URL the farm handed out: when
    it does not answer, the farm may name a host this machine does not reach."""
    hint = " (a farm for other machines names its host with --bind ADDRESS or --advertise " \
        "HOST: docs/multi-host.md)" if error.fault == "unavailable" else ""
    return f"magarro render: {what}: {error}{hint}"


async def render_through_agents(args) -> int:
    """The farm path of `magarro render` (exit status as the command's)."""
    import asyncio

    import contextlib

    from magarro.agents.scene_package import ScenePackageError, pack_scene
    from magarro.render.scene import SceneError, load_scene
    from magarro.render.variant import VariantError

    from magarro.agents.output_files import OutputError, write_files
    from magarro.agents.render_options import output_paths

    out, out_exr = output_paths(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    progress = ProgressLine(started)
    try:
        # The scene is loaded and checked here, before any agent starts: Mitsuba's own message
        # for a typo, a missing file or a non-finite emitter comes back in seconds.
        progress.phase("loading the scene")
        loaded = await asyncio.to_thread(load_scene, args.scene, width=args.width,
                                         height=args.height, variant=args.variant)
        baseline, departures = scene_baseline(loaded, spp=args.spp, max_depth=args.max_depth)
        loaded.baseline = baseline
        package = await asyncio.to_thread(pack_scene, args.scene, width=args.width,
                                          height=args.height, baseline=baseline,
                                          asset_dirs=args.asset_dir)
    except (SceneError, ScenePackageError, VariantError, ValueError, OSError) as error:
        progress.end()
        print(f"magarro render: {error}", file=sys.stderr)
        return 1
    progress.phase("starting agents")
    if args.xmpp:   # nothing there: said before the platform's imports (seconds under load)
        from magarro.agents.server_answers import require_server
        from magarro.platform.launcher import parse_xmpp_address

        await require_server(*parse_xmpp_address(args.xmpp))
    # The platform's modules (SPADE, aiohttp: seconds to import) only once the scene is good.
    from magarro.agents.agent_processes import AgentProcesses
    from magarro.agents.blob_store import BlobError
    from magarro.agents.client import RenderClient
    from magarro.agents.farm import RenderFarm
    from magarro.ontology.rendering import Level, Rules, WorkFailed, WorkRequest, WorkResult
    from magarro.agents.commands.farm_connection import farm_endpoint
    from magarro.platform.credentials import SecretsError
    from magarro.platform.launcher import PlatformError, new_run_dir

    async with contextlib.AsyncExitStack() as stack:
        if args.xmpp:
            try:
                endpoint, token = farm_endpoint(args)
            except (PlatformError, SecretsError, ValueError) as error:
                print(f"magarro render: {error}", file=sys.stderr)
                return 1
            run_dir = new_run_dir("runs", prefix="render")
            # This process's messages; MAGARRO_TRACE set to the served platform's trace file
            # puts them beside everyone else's.
            trace_path = Path(os.environ.setdefault("MAGARRO_TRACE", str(run_dir / "trace.jsonl")))
            client = await stack.enter_async_context(
                RenderClient(endpoint, ams=args.ams, token=token))
            if args.agents:
                extra = AgentProcesses(endpoint, client.ams, run_dir, token=token,
                                       rules=args.rule_file, variant=args.variant)
                stack.push_async_callback(extra.stop)
                extra.start(args.agents, threads=args.threads)
            agents = f"the platform's agents at {args.xmpp}" + (
                f" and {args.agents} more" if args.agents else "")
        else:
            count = 1 if args.agents is None else args.agents
            farm = await stack.enter_async_context(RenderFarm(
                agents=count, threads=args.threads, rules=args.rule_file, variant=args.variant,
                state_dir=args.state, live_view=args.live))
            client = await stack.enter_async_context(farm.client())
            run_dir, trace_path = farm.info.run_dir, farm.info.trace_path
            agents = f"{count} agent processes"
            if farm.live is not None:
                print(f"live trace viewer: {farm.live.url}", flush=True)
        progress.phase("storing the scene")
        try:
            ref = await client.store(package)
        except BlobError as error:
            print(blob_failure("cannot store the scene", error), file=sys.stderr)
            return 1
        work = WorkRequest(work_id=work_id_of(ref.sha256, args), scene=ref,
                           scene_name=str(args.scene)[:4096], level=args.level, tasks=args.tasks,
                           optimisation=Level(args.opt), spp=args.spp, max_depth=args.max_depth,
                           variant=args.variant, rules=Rules(args.rule_set),
                           time_budget=args.time_budget, target_error=args.target_error,
                           requires=requirement_of(args))
        progress.end()
        print(f"work {work.work_id}: {args.scene} at level {args.level}, --opt {args.opt}, "
              f"{agents}; run folder {run_dir}", flush=True)
        outcome = await client.render(work, timeout=args.timeout,
                                      on_progress=progress.work)
        progress.end()
        if not outcome.ok or not isinstance(outcome.content, WorkResult):
            reason = outcome.content.reason if isinstance(outcome.content, WorkFailed) \
                else f"{outcome.kind} {outcome.reason}"
            print(f"magarro render: the work failed: {reason}", file=sys.stderr)
            _copy_trace(trace_path, out)
            return 1
        result: WorkResult = outcome.content
        try:
            images = {out: await client.fetch(result.image_png),
                      out_exr: await client.fetch(result.image_exr)}
            report = json.loads(await client.fetch(result.report))
        except BlobError as error:
            print(blob_failure("cannot fetch the result", error), file=sys.stderr)
            return 1
    try:
        # Both images or neither: a full disk leaves no truncated EXR beside a good PNG.
        await asyncio.to_thread(write_files, images)
    except OutputError as error:
        print(f"magarro render: {error}", file=sys.stderr)
        return 1
    wall = time.perf_counter() - started
    report["wall_seconds"] = wall
    report["baseline"] = baseline_report(loaded, departures)
    report["error"], report["unoptimised"] = await asyncio.to_thread(
        _error_against_reference, args, out, loaded)
    _copy_trace(trace_path, out)
    report["trace"] = str(out.with_suffix(".trace.jsonl"))
    summary = summary_text(report)
    try:
        await asyncio.to_thread(write_files, {
            out.with_suffix(".json"): json.dumps(report, indent=2).encode(),
            out.with_suffix(".txt"): summary.encode()})
    except OutputError as error:
        print(f"magarro render: {error}", file=sys.stderr)
        return 1
    print(summary)
    return 0


def _error_against_reference(args, out: Path, loaded) -> tuple[dict | None, dict | None]:
    """relMSE, RMSE and FLIP of the image against --reference, or a cached reference render of
    the scene loaded before the farm (`loaded`, with the render's baseline); with
    --baseline-run also the unoptimised render's (plain Mitsuba, one process, the scene's own
    integrator at the baseline's depth) time and error against the same reference."""
    if args.no_reference:
        return None, None
    from magarro.render.image_io import read_exr
    from magarro.render.metrics import error_report
    from magarro.render.reference import reference_for

    image = read_exr(out.with_suffix(".exr"))
    reference, note = reference_for(loaded, path=args.reference, spp=args.reference_spp,
                                    cache_dir=args.cache_dir)
    if reference.shape[:2] != image.shape[:2]:
        return {"reference": note, "problem": f"reference is {reference.shape[1]}x"
                f"{reference.shape[0]}, the image {image.shape[1]}x{image.shape[0]}"}, None
    error = {"reference": note, **error_report(reference, image).as_dict()}
    if not args.baseline_run:
        return error, None
    b = loaded.baseline
    loaded.render(spp=1, max_depth=b.max_depth, seed=1)   # compile first: time the render only
    t0 = time.perf_counter()
    plain = loaded.render(spp=b.spp, max_depth=b.max_depth, seed=2)
    seconds = time.perf_counter() - t0
    return error, {"seconds": seconds, "spp": b.spp, "max_depth": b.max_depth,
                   **error_report(reference, plain).as_dict()}


def _copy_trace(trace_path: Path, out: Path) -> None:
    if trace_path and Path(trace_path).is_file():
        try:
            shutil.copyfile(trace_path, out.with_suffix(".trace.jsonl"))
        except OSError as error:  # the trace stays in the run folder
            out.with_suffix(".trace.jsonl").unlink(missing_ok=True)
            print(f"magarro render: trace not copied beside the image ({error.strerror}); it "
                  f"is {trace_path}", file=sys.stderr)
