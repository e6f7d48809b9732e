"""Depth cuts give bias, not noise: plain Mitsuba at fewer bounces than the baseline, same reference.

    .venv/bin/python bench/depth_bias.py [--width 160 --height 120 --reference-spp 4096]

Renders the full image in this process at each depth and sample count and prints relMSE against
the cached reference (the baseline depth) and the mean brightness relative to it. The error at
a cut depth stays high as samples grow: the floor is the bias of the missing bounces. That is
what sets MAgarRO's error when the rules' Rl lowers max_depth (docs/benchmarks.md).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="hetero")
    parser.add_argument("--width", type=int, default=160)
    parser.add_argument("--height", type=int, default=120)
    parser.add_argument("--max-depth", type=int, default=8, help="the baseline depth (of the reference)")
    parser.add_argument("--reference-spp", type=int, default=4096)
    parser.add_argument("--depths", default="8,7,6,4")
    parser.add_argument("--spps", default="75,256")
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results" / "depth_bias.json")
    args = parser.parse_args()

    from magarro.render.metrics import relmse
    from magarro.render.reference import reference_image
    from magarro.render.scene import load_scene
    from magarro.scenes import Baseline

    scene = load_scene(args.scene, width=args.width, height=args.height,
                       baseline=Baseline(spp=256, max_depth=args.max_depth))
    reference, _, _ = reference_image(scene, spp=args.reference_spp)
    rows = []
    print(f"{args.scene} {scene.width}x{scene.height}, reference {args.reference_spp} spp at depth {args.max_depth}")
    print("depth   spp   relMSE   brightness / reference")
    for depth in (int(d) for d in args.depths.split(",")):
        for spp in (int(s) for s in args.spps.split(",")):
            image = scene.render(spp=spp, max_depth=depth, seed=5)
            row = {"depth": depth, "spp": spp, "relmse": relmse(reference, image),
                   "brightness": float(image.mean() / reference.mean())}
            rows.append(row)
            print(f"{depth:5d} {spp:5d}  {row['relmse']:.5f}  {row['brightness']:.4f}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"scene": args.scene, "width": scene.width, "height": scene.height,
                                    "reference_spp": args.reference_spp, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
