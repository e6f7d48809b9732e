"""`magarro render SCENE -o OUT.png`: render through the agents (or `--local`, in this process).

Through the agents it starts a render farm (`magarro.agents.farm`: embedded XMPP server, AMS,
DF, Repository, Blackboard, Analyst, Master, and `--agents` render agent processes), or joins
an existing platform (`--xmpp`), sends the work to the Master and waits, with a progress bar.
Next to OUT.png it writes OUT.exr (linear), OUT.json (the report: phases, per task its agent,
C, Nd, S, chosen Rl, Ls, Ibs, T_est and T_real, error against the reference next to the run
time, what was left out), OUT.txt (the same, readable) and OUT.trace.jsonl (every ACL message).

Every option is checked before anything starts (`magarro.agents.render_options`: exit 2, one
line per problem); the images, then the report, are written all or nothing
(`magarro.agents.output_files`). Exit status: 0 done, 1 the work or a write failed, 2 bad
input or a platform that cannot start or was lost, 130/143 stopped by SIGINT/SIGTERM; `serve`
exits 3 when its XMPP server or a service connection is gone.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import sys
import time
from pathlib import Path

from magarro.agents.agent_command import tag

LEVELS = ("VS", "S", "N", "B", "VB")
EXIT_FARM_BROKEN = 3      # `serve`: its XMPP server or a service connection is gone


def register(subparsers) -> None:
    from magarro.render.commands import add_local_arguments

    parser = subparsers.add_parser(
        "render", help="render a scene through the agents (or --local, in this process)")
    add_local_arguments(parser)
    parser.add_argument("--agents", type=int,
                        help="render agent processes to start on this machine (default 1, "
                             "using all its cores; with --xmpp 0: the agents already connected "
                             "render)")
    parser.add_argument("--threads", type=int, help="CPU threads for all agents together")
    parser.add_argument("--opt", choices=LEVELS, default="N", help="optimisation level")
    parser.add_argument("--xmpp", metavar="HOST[:PORT]",
                        help="join the platform served there (`magarro serve`) and its agents")
    parser.add_argument("--ams", help="the AMS's JID on --xmpp (default ams@HOST)")
    _token_options(parser)
    parser.add_argument("--rules", default="samples", metavar="samples|paper|FILE",
                        help="samples (default): samples per task where they lower the error "
                             "most, the scene's depth (unbiased); paper: the paper's fuzzy rules "
                             "(fewer samples and less depth, bands: biased); FILE: a fuzzy rule "
                             "file used as the paper's")
    parser.add_argument("--time", type=float, metavar="SECONDS", dest="time_budget",
                        help="wall-time budget of the work (from its request to the image)")
    parser.add_argument("--target-error", type=float, metavar="RELMSE",
                        help="stop at this relMSE, estimated from the samples' own variance")
    parser.add_argument("--require-tag", action="append", default=[], type=tag, metavar="TAG",
                        help="only agents advertising this tag render the work (repeatable; "
                             "with --xmpp: `magarro agent --tag TAG`); it waits for one")
    parser.add_argument("--require-variant", type=backend, metavar="VARIANT",
                        help="only agents running this variant render the work: a backend "
                             "(llvm, scalar, cuda) or a full name (llvm_ad_rgb)")
    parser.add_argument("--state", type=Path,
                        help="folder of the Blackboard, Repository and Master state (a rerun "
                             "with the same state and work renders nothing twice)")
    parser.add_argument("--timeout", type=float, default=24 * 3600.0, help="seconds to wait")
    parser.add_argument("--live", action="store_true",
                        help="serve the live ACL trace viewer on a loopback port while it runs")
    parser.add_argument("--asset-dir", type=Path, action="append", default=[],
                        help="a folder outside the scene's folder whose files the scene may "
                             "read and the agents receive (repeatable)")
    parser.add_argument("--baseline-run", action="store_true",
                        help="also render the unoptimised image in this process (plain Mitsuba, "
                             "the scene's settings) and report time saved and error paid")
    parser.add_argument("--detach", action="store_true",
                        help="with --xmpp: queue the work on the served farm, print its id and "
                             "return (`magarro status ID`); the Master writes its image")
    from magarro.agents.queue_commands import add_work_arguments

    add_work_arguments(parser)
    parser.set_defaults(run=run)
    register_serve(subparsers)


def backend(text: str) -> str:
    """An argparse type: a Mitsuba backend or variant name, as a requirement names it."""
    import re

    if not re.fullmatch(r"(scalar|llvm|cuda)(_[a-z_]+)?", text):
        raise argparse.ArgumentTypeError(f"{text!r} is not a variant: scalar, llvm or cuda, or "
                                         "a full name such as llvm_ad_rgb")
    return text


def _token_options(parser) -> None:
    parser.add_argument("--ca-file", type=Path, help="the --xmpp server's certificate (PEM, "
                        "`magarro serve` prints it): verify the server with it")
    parser.add_argument("--token", help="the served farm's join token, with --xmpp (visible to "
                                        "`ps`: prefer --token-file or $MAGARRO_JOIN_TOKEN)")
    parser.add_argument("--token-file", type=Path,
                        help="owner-only file holding the join token (`magarro serve` names it)")


def rule_choice(value: str) -> tuple[str, Path | None]:
    """`--rules`: (rule set name, fuzzy rule file for the agents or None for the shipped one)."""
    if value in ("samples", "paper"):
        return value, None
    path = Path(value)
    if not path.is_file():
        raise ValueError(f"--rules {value}: neither samples, paper nor a rule file")
    return "paper", path


def run(args: argparse.Namespace) -> int:
    if args.detach:
        from magarro.agents.queue_commands import submit_detached

        return submit_detached(args)
    if args.frames:
        print("magarro render: --frames renders a frame range through the queue: use "
              "--xmpp ... --detach, or `magarro submit`", file=sys.stderr)
        return 2
    from magarro.agents.render_options import OptionError, check_render

    try:
        check_render(args)
    except OptionError as error:
        print(f"magarro render: {error}", file=sys.stderr)
        return 2
    try:
        args.rule_set, args.rule_file = rule_choice(str(args.rules))
    except ValueError as error:
        print(f"magarro render: {error}", file=sys.stderr)
        return 2
    if args.local:
        from magarro.render.commands import run_local

        return run_local(args)
    from magarro.platform.launcher import _run_async

    return _run_async(lambda: _render(args), name="magarro render")


def blob_failure(what: str, error) -> str:
    """One line for a `BlobError` of the farm's Repository, whose URL the farm handed out: when
    it does not answer, the farm may name a host this machine does not reach."""
    hint = " (a farm for other machines names its host with --bind ADDRESS or --advertise " \
        "HOST: docs/multi-host.md)" if error.fault == "unavailable" else ""
    return f"magarro render: {what}: {error}{hint}"


def requirement_of(args):
    """The work's `requirement` from --require-tag / --require-variant (None: any agent)."""
    from magarro.ontology.rendering import Requirement

    tags = tuple(dict.fromkeys(args.require_tag))
    if not tags and not args.require_variant:
        return None
    return Requirement(tags=tags, variant=args.require_variant)


def work_id_of(scene_sha256: str, args) -> str:
    """The same scene and settings give the same work id: a rerun resumes (Blackboard)."""
    key = json.dumps([scene_sha256, args.level, args.tasks, args.opt, args.spp, args.max_depth,
                      args.variant] + ([] if getattr(args, "rule_set", "samples") == "samples"
                                       and not getattr(args, "time_budget", None)
                                       and not getattr(args, "target_error", None) else
                                       [args.rule_set, args.time_budget, args.target_error]),
                     sort_keys=True)
    return "w-" + hashlib.sha256(key.encode()).hexdigest()[:16]


async def _render(args) -> int:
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
    # The platform's modules (SPADE, aiohttp: seconds to import) only once the scene is good.
    from magarro.agents.agent_processes import AgentProcesses
    from magarro.agents.blob_store import BlobError
    from magarro.agents.client import RenderClient
    from magarro.agents.farm import RenderFarm
    from magarro.ontology.rendering import Level, RuleSet, WorkFailed, WorkRequest, WorkResult
    from magarro.platform.admission import TOKEN_ENV
    from magarro.platform.credentials import SecretsError, read_token
    from magarro.platform.launcher import new_run_dir, parse_xmpp_address
    from magarro.platform.xmpp_server import XmppEndpoint

    async with contextlib.AsyncExitStack() as stack:
        if args.xmpp:
            host, port = parse_xmpp_address(args.xmpp)
            if args.ca_file is not None and not args.ca_file.is_file():
                print(f"magarro render: --ca-file {args.ca_file}: no such file", file=sys.stderr)
                return 1
            endpoint = XmppEndpoint(domain=host, port=port, kind="external",
                                    certificate=args.ca_file)
            run_dir = new_run_dir("runs", prefix="render")
            # This process's messages; MAGARRO_TRACE set to the served platform's trace file
            # puts them beside everyone else's.
            trace_path = Path(os.environ.setdefault("MAGARRO_TRACE", str(run_dir / "trace.jsonl")))
            try:
                token = read_token(token=args.token, token_file=args.token_file, env=TOKEN_ENV)
            except SecretsError as error:
                print(f"magarro render: {error}", file=sys.stderr)
                return 1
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
                           variant=args.variant, rules=RuleSet(args.rule_set),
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


def scene_baseline(loaded, *, spp: int | None, max_depth: int | None):
    """The baseline of a render: the scene's own sample count and depths, each replaced only by
    the flag that names it; (baseline, departures: one line per flag that changed something)."""
    from magarro.scenes import Baseline

    own = loaded.baseline
    baseline = Baseline(spp=spp or own.spp, max_depth=max_depth or own.max_depth,
                        rr_depth=own.rr_depth)
    departures = []
    if spp and spp != own.spp:
        departures.append(f"--spp {spp} instead of the scene's {own.spp} samples per pixel")
    if max_depth and max_depth != own.max_depth:
        departures.append(f"--max-depth {max_depth} instead of the scene's "
                          f"{_depth_text(own.max_depth)}")
    return baseline, departures


def baseline_report(loaded, departures: list[str]) -> dict:
    """What the report says about the baseline: the scene's integrator, sampler, film and
    filter as Mitsuba loaded them, the settings used and every departure from the scene."""
    sensor = loaded.sensor
    film, sampler = sensor.film(), sensor.sampler()
    b = loaded.baseline
    return {"spp": b.spp, "max_depth": b.max_depth, "rr_depth": b.rr_depth,
            "integrator": loaded.integrator_description,
            "sampler": sampler.class_name(), "film": f"{film.class_name()} {loaded.width}x{loaded.height}",
            "filter": f"{film.rfilter().class_name()} (radius {film.rfilter().radius():g})",
            "departures": list(departures)}


def _depth_text(depth: int) -> str:
    return "unbounded depth (-1)" if depth == -1 else f"depth {depth}"


def _error_against_reference(args, out: Path, loaded) -> tuple[dict | None, dict | None]:
    """relMSE, RMSE and FLIP of the image against --reference, or a cached reference render of
    the scene loaded before the farm (`loaded`, with the render's baseline); with
    --baseline-run also the unoptimised render's (plain Mitsuba, one process, the scene's own
    integrator at the baseline's depth) time and error against the same reference."""
    if args.no_reference:
        return None, None
    import numpy as np

    from magarro.render.image_io import read_exr
    from magarro.render.metrics import error_report
    from magarro.render.reference import reference_image

    image = read_exr(out.with_suffix(".exr"))
    if args.reference:
        reference = read_exr(args.reference) if args.reference.suffix.lower() == ".exr" \
            else np.load(args.reference, allow_pickle=False)
        note = str(args.reference)
    else:
        spp = args.reference_spp or 4 * loaded.baseline.spp
        t0 = time.perf_counter()
        reference, path, cached = reference_image(loaded, spp=spp, cache_dir=args.cache_dir)
        note = f"{path} ({spp} spp, {'cached' if cached else f'rendered in {time.perf_counter() - t0:.1f}s'})"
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
        """`status`: a `magarro.agents.client.WorkStatus`."""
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
    tiles come back (`status` is a `magarro.agents.client.WorkStatus`)."""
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


def summary_text(report: dict) -> str:
    """The readable summary of a report."""
    lines = [f"work {report['work_id']}: {report.get('scene')} {report['image'][0]}x"
             f"{report['image'][1]}, level {report['level']}, --opt {report['optimisation']}, "
             f"{report['tasks']} tasks on {len(report['agents'])} agents, "
             f"{report['auction_rounds']} auction rounds"]
    phases = ", ".join(f"{k} {v:.2f}s" for k, v in report["phases_seconds"].items())
    estimated = report.get("estimated_relmse")
    lines.append(f"time: {report.get('wall_seconds', report['total_seconds']):.2f}s wall "
                 f"({phases})" + (f"; estimated relMSE {estimated:.4g}" if estimated else ""))
    if report.get("rules"):
        lines.append(f"rules: {report['rules']}" + ("; biased: " + "; ".join(report["biased"])
                                                    if report.get("biased") else "; unbiased"))
    if report.get("kernels") is not None:
        lines.append(f"kernels compiled per agent: {report['kernels']}")
    base = report.get("baseline") or {}
    if "integrator" in base:
        lines.append(f"baseline: {base['spp']} spp, {_depth_text(base['max_depth'])}, rr_depth "
                     f"{base['rr_depth']}; integrator {base['integrator']}; sampler "
                     f"{base['sampler']}, film {base['film']}, filter {base['filter']}")
        lines += [f"departure from the scene: {d}" for d in base.get("departures", ())]
    error = report.get("error")
    if error and "relmse" in error:
        lines.append(f"error: relMSE {error['relmse']:.4g}  RMSE {error['rmse']:.4g}  "
                     f"FLIP {error.get('flip', float('nan')):.4g}  against {error['reference']}")
    elif error:
        lines.append(f"error: not measured: {error.get('problem')}")
    plain = report.get("unoptimised")
    if plain and error and "relmse" in error:
        render_s = report["phases_seconds"].get("rendering", 0.0)
        lines.append(f"unoptimised (plain Mitsuba, one process, {plain['spp']} spp, depth "
                     f"{plain['max_depth']}): {plain['seconds']:.2f}s, relMSE "
                     f"{plain['relmse']:.4g}, FLIP {plain['flip']:.4g}; this render's rendering "
                     f"phase {render_s:.2f}s ({render_s / plain['seconds']:.2f}x), wall "
                     f"{report.get('wall_seconds', 0):.2f}s, error x"
                     f"{error['relmse'] / max(plain['relmse'], 1e-12):.2f}")
    lines.append("task  agent                    C      Nd     S      Rl  Ls  Ibs  depth  spp  "
                 "band  T_est    T_real")
    for t in report["per_task"]:
        t_est = f"{t['t_est']:.3f}" if t.get("t_est") else "-"
        lines.append(f"{t['task']:>4}  {t['agent'].split('@')[0][:22]:<22}  {t['C']:.3f}  "
                     f"{t['Nd']:.3f}  {t['S']:<6} {t['Rl'] or '-':<3} {t['Ls'] or '-':<3} "
                     f"{t['Ibs'] or '-':<4} {t['max_depth']:<6} {t['spp']:<4} {t['band']:<5} "
                     f"{t_est:<8} {t['t_real']:.3f}{'  (reused)' if t['reused'] else ''}")
    for agent, record in report.get("credits", {}).items():
        lines.append(f"credit {agent.split('@')[0]}: {record['credit']:+.2f} "
                     f"({record['finished']} done, {record['failed']} failed, "
                     f"{record['timed_out']} timed out)")
    for note in report.get("left_out", []):
        lines.append(f"left out: {note}")
    for event in report.get("events", []):
        lines.append(f"event: {event}")
    return "\n".join(lines) + "\n"


def register_serve(subparsers) -> None:
    from magarro.platform.launcher import bind_options

    parser = subparsers.add_parser(
        "serve", help="keep a render farm running: platform, MAgarRO services, render agents")
    parser.add_argument("--agents", type=int, default=0,
                        help="render agent processes to start on this machine (default 0)")
    parser.add_argument("--threads", type=int, help="CPU threads for all agents together")
    parser.add_argument("--xmpp", metavar="HOST[:PORT]",
                        help="use this existing XMPP server instead of the embedded one")
    bind_options(parser)
    parser.add_argument("--port", type=int, default=0, help="client port of the embedded XMPP "
                        "server (default: a free one; agents elsewhere and firewalls need it)")
    parser.add_argument("--repository-port", type=int, default=0, help="HTTP port of the "
                        "Repository, where agents fetch scenes and put tiles (default: a free one)")
    parser.add_argument("--password", help="password of the platform's own accounts on --xmpp, "
                        "if an operator made them (default: generated, kept in the state folder)")
    parser.add_argument("--ca-file", type=Path, help="the --xmpp server's certificate (PEM): "
                        "the farm's agents verify the server with it")
    parser.add_argument("--rules", type=Path, help="fuzzy rule file for the render agents")
    parser.add_argument("--variant", help="Mitsuba variant of the render agents")
    parser.add_argument("--state", type=Path, help="folder of the Blackboard, Repository and "
                        "Master state and of the farm's secrets (join token), kept across "
                        "restarts")
    parser.add_argument("--live", action="store_true", help="serve the live trace viewer")
    parser.add_argument("--web", type=int, metavar="PORT",
                        help="serve the dashboard (queue, previews, agents, trace, controls) "
                             "on this port (0: a free one); see docs/dashboard.md")
    parser.add_argument("--web-bind", default="127.0.0.1", metavar="HOST",
                        help="the dashboard's address (default loopback; any other address "
                             "requires the farm's join token of every request)")
    parser.set_defaults(run=run_serve)


def run_serve(args) -> int:
    from magarro.agents.render_options import OptionError, check_serve

    try:  # before SPADE and the farm are even imported
        check_serve(args)
    except OptionError as error:
        print(f"magarro serve: {error}", file=sys.stderr)
        return 2
    import contextlib

    from magarro.agents.farm import RenderFarm
    from magarro.platform.launcher import _run_async, admission_lines

    for option, port in (("--port", args.port), ("--repository-port", args.repository_port),
                         ("--web", args.web)):
        if port is not None and not 0 <= port < 65536:
            print(f"magarro: {option} {port}: expected 1 to 65535, or 0 for a free port",
                  file=sys.stderr)
            return 2

    async def main() -> int:
        async with RenderFarm(agents=args.agents, threads=args.threads, xmpp=args.xmpp,
                              bind=args.bind, advertise=args.advertise, port=args.port,
                              repository_port=args.repository_port, password=args.password,
                              ca_file=args.ca_file, rules=args.rules, variant=args.variant,
                              state_dir=args.state,
                              live_view=args.live) as farm, contextlib.AsyncExitStack() as stack:
            endpoint = farm.info.endpoint
            print(f"farm up: xmpp={endpoint.domain}:{endpoint.port} ams={farm.info.ams} "
                  f"master={farm.jids['master']} repository={farm.repository.base_url} "
                  f"agents={args.agents} run={farm.info.run_dir} "
                  f"trace={farm.info.trace_path} token-file={farm.info.token_file} "
                  f"certificate={farm.info.certificate or 'external'}", flush=True)
            print(admission_lines(farm.info), flush=True)
            if farm.live is not None:
                print(f"live trace viewer: {farm.live.url}", flush=True)
            if args.web is not None:
                from magarro.agents.dashboard import FarmDashboard
                try:
                    dashboard = await stack.enter_async_context(
                        FarmDashboard(farm, host=args.web_bind, port=args.web))
                except OSError as error:
                    print(f"magarro serve: --web {args.web_bind}:{args.web}: {error}",
                          file=sys.stderr)
                    return 1
                print(f"dashboard: {dashboard.url}", flush=True)
            try:
                reason = await farm.broken()
            finally:
                print("farm stopping", flush=True)
        print(f"magarro serve: {reason}; stopping (exit {EXIT_FARM_BROKEN})", file=sys.stderr,
              flush=True)
        return EXIT_FARM_BROKEN

    return _run_async(main, name="magarro serve")
