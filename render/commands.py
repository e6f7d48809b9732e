"""`magarro render --local SCENE -o OUT`: the whole pipeline in one process, no agents.

Registration is cheap: Mitsuba is imported inside `run`. Other layers can reuse
`add_local_arguments(parser)` and `run_local(args)`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def register(subparsers) -> None:
    parser = subparsers.add_parser("render", help="render a scene (--local: in this process, no agents)")
    add_local_arguments(parser)
    parser.set_defaults(run=run)


def add_local_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scene", help="built-in scene name (cornell, hetero) or a Mitsuba XML file")
    parser.add_argument("--local", action="store_true", help="render in this process, without agents")
    parser.add_argument("-o", "--output", type=Path, required=True, help="output PNG (EXR and JSON beside it)")
    parser.add_argument("--width", type=int)
    parser.add_argument("--height", type=int)
    parser.add_argument("--spp", type=int, help="samples per pixel (default: the scene's baseline)")
    parser.add_argument("--max-depth", type=int, help="path depth (default: the scene's baseline)")
    parser.add_argument("--level", type=int, default=3, choices=(1, 2, 3), help="partitioning level")
    parser.add_argument("--tasks", type=int, default=16, help="about how many tasks")
    parser.add_argument("--min-size", type=int, default=8, help="smallest task side in pixels")
    parser.add_argument("--band", type=int, default=2, help="interpolation band in pixels")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--variant", help="Mitsuba variant (default: llvm_ad_rgb, else scalar_rgb; env MAGARRO_VARIANT)")
    parser.add_argument("--reference", type=Path, help="reference image (EXR or .npy) to report error against")
    parser.add_argument("--reference-spp", type=int, help="spp of the cached reference render when no --reference")
    parser.add_argument("--no-reference", action="store_true", help="report no error")
    parser.add_argument("--cache-dir", type=Path, help="folder of cached references (default: MAGARRO_CACHE_DIR)")


def run(args: argparse.Namespace) -> int:
    if not args.local:
        print("magarro render: only --local is provided here (the agents path is `magarro render` "
              "from magarro.agents)", file=sys.stderr)
        return 2
    return run_local(args)


def run_local(args: argparse.Namespace) -> int:
    import numpy as np

    from magarro.render.image_io import read_exr, write_exr, write_grey_png, write_png
    from magarro.render.local import LocalOptions, render_local, report
    from magarro.render.reference import reference_image
    from magarro.render.scene import SceneError, load_scene
    from magarro.render.variant import VariantError
    from magarro.scenes import Baseline

    try:
        scene = load_scene(args.scene, width=args.width, height=args.height, variant=args.variant)
        if args.spp or args.max_depth:
            scene.baseline = Baseline(spp=args.spp or scene.baseline.spp,
                                      max_depth=args.max_depth or scene.baseline.max_depth,
                                      rr_depth=scene.baseline.rr_depth)
        options = LocalOptions(level=args.level, tasks=args.tasks, min_size=args.min_size,
                               band=args.band, seed=args.seed)
        reference, reference_note = None, None
        if args.reference:
            reference = read_exr(args.reference) if args.reference.suffix.lower() == ".exr" \
                else np.load(args.reference, allow_pickle=False)
            reference_note = str(args.reference)
        elif not args.no_reference:
            spp = args.reference_spp or 4 * scene.baseline.spp
            reference, path, cached = reference_image(scene, spp=spp, cache_dir=args.cache_dir)
            reference_note = f"{path} ({spp} spp, {'cached' if cached else 'rendered now'})"
        result = render_local(scene, options, reference=reference)
    except (SceneError, VariantError, ValueError, OSError) as error:
        print(f"magarro render: {error}", file=sys.stderr)
        return 1
    out = args.output if args.output.suffix.lower() == ".png" else args.output.with_suffix(".png")
    out.parent.mkdir(parents=True, exist_ok=True)
    write_png(out, result.image)
    write_exr(out.with_suffix(".exr"), result.image)
    write_grey_png(out.with_name(out.stem + "-importance.png"), result.importance.grey())
    data = report(result, scene, reference=reference_note)
    out.with_suffix(".json").write_text(json.dumps(data, indent=2))
    phases = ", ".join(f"{k} {v:.2f}s" for k, v in result.phases.items())
    error = f" relMSE {result.error.relmse:.4g} RMSE {result.error.rmse:.4g} FLIP {result.error.flip:.4g}" \
        if result.error else ""
    print(f"{out}: {scene.width}x{scene.height}, {len(result.tiles)} tasks, {phases};{error}")
    for note in result.partition.left_out:
        print(f"  could be left out: {note}")
    for rejected in result.composition.rejected:
        print(f"  REJECTED tile {rejected.task_id}: {rejected.reason}")
    return 0 if result.composition.complete else 1
