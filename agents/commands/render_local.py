"""`magarro render --local SCENE -o OUT`: the whole pipeline in this process, no agents.

Importance map, partition, tiles at the scene's baseline and composition (`magarro.render.local`);
next to OUT.png it writes OUT.exr, OUT-importance.png and OUT.json (the report). Exit status 0,
1 when the scene cannot be rendered or a tile was rejected.
"""

from __future__ import annotations

import argparse
import json
import sys


def run_local(args: argparse.Namespace) -> int:
    from magarro.agents.render_options import local_setting, output_paths
    from magarro.render.image_io import write_exr, write_grey_png, write_png
    from magarro.render.local import LocalOptions, render_local, report
    from magarro.render.reference import reference_for
    from magarro.render.scene import SceneError, load_scene
    from magarro.render.variant import VariantError

    try:
        scene = load_scene(args.scene, width=args.width, height=args.height, variant=args.variant)
        scene.baseline = scene.baseline.overridden(spp=args.spp or None,
                                                   max_depth=args.max_depth or None)
        options = LocalOptions(level=args.level, tasks=args.tasks,
                               min_size=local_setting(args, "--min-size"),
                               band=local_setting(args, "--band"),
                               seed=local_setting(args, "--seed"))
        reference, reference_note = None, None
        if not args.no_reference:
            reference, reference_note = reference_for(scene, path=args.reference,
                                                      spp=args.reference_spp,
                                                      cache_dir=args.cache_dir)
        result = render_local(scene, options, reference=reference)
    except (SceneError, VariantError, ValueError, OSError) as error:
        print(f"magarro render: {error}", file=sys.stderr)
        return 1
    out, out_exr = output_paths(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_png(out, result.image)
    write_exr(out_exr, result.image)
    write_grey_png(out.with_name(out.stem + "-importance.png"), result.importance.grey())
    data = report(result, scene, reference=reference_note)
    out.with_suffix(".json").write_text(json.dumps(data, indent=2))
    phases = ", ".join(f"{k} {v:.2f}s" for k, v in result.phases.items())
    error = f" relMSE {result.error.relmse:.4g} RMSE {result.error.rmse:.4g} FLIP " \
        f"{result.error.flip:.4g}" if result.error else ""
    print(f"{out}: {scene.width}x{scene.height}, {len(result.tiles)} tasks, {phases};{error}")
    for note in result.partition.left_out:
        print(f"  could be left out: {note}")
    for rejected in result.composition.rejected:
        print(f"  REJECTED tile {rejected.task_id}: {rejected.reason}")
    return 0 if result.composition.complete else 1
