"""A work's settings from the command's flags (`magarro render`, `submit`, the dashboard).

- `scene_baseline`: the scene's own samples and depths, each replaced only by the flag naming it;
- `rule_choice`: `--rules samples|paper|FILE`;
- `requirement_of`: `--require-tag` / `--require-variant` as the work's requirement;
- `work_id_of`: the same scene and settings give the same work id, so a rerun resumes.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

LEVELS = ("VS", "S", "N", "B", "VB")   # --opt: the paper's optimisation levels


def scene_baseline(loaded, *, spp: int | None, max_depth: int | None):
    """The baseline of a render: the scene's own sample count and depths, each replaced only by
    the flag that names it; (baseline, departures: one line per flag that changed something)."""
    own = loaded.baseline
    baseline = own.overridden(spp=spp or None, max_depth=max_depth or None)
    departures = []
    if spp and spp != own.spp:
        departures.append(f"--spp {spp} instead of the scene's {own.spp} samples per pixel")
    if max_depth and max_depth != own.max_depth:
        departures.append(f"--max-depth {max_depth} instead of the scene's "
                          f"{depth_text(own.max_depth)}")
    return baseline, departures


def depth_text(depth: int) -> str:
    """The depth as the report says it (-1: no limit)."""
    return "unbounded depth (-1)" if depth == -1 else f"depth {depth}"


def rule_choice(value: str) -> tuple[str, Path | None]:
    """`--rules`: (rule set name, fuzzy rule file for the agents or None for the shipped one)."""
    if value in ("samples", "paper"):
        return value, None
    path = Path(value)
    if not path.is_file():
        raise ValueError(f"--rules {value}: neither samples, paper nor a rule file")
    return "paper", path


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
