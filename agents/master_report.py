"""The report of one work (workflow step 8): times per phase and per task, the settings each
agent's rules chose, credits, and what was left out for this scene. JSON-friendly values only;
the `magarro render` command adds the error against the reference and writes it next to the
image."""

from __future__ import annotations

from magarro.ontology.rendering import split_row_id


def _shallower(depth: int, baseline) -> bool:
    """A finite depth below the baseline's (-1, Mitsuba's unbounded depth: any positive one is)."""
    return 0 < depth and (baseline.unbounded or depth < baseline.max_depth)


def _left_out(analysis, tiles, baseline) -> list[str]:
    notes = list(analysis.left_out)
    capped = sum(1 for t in tiles if any("shorter side" in n for n in getattr(t, "left_out", ())))
    if capped:
        notes.append(f"{capped} tasks had their band narrowed to a tenth of their shorter side")
    no_band = sum(1 for t in tiles if t.spec.band == 0)
    if tiles and no_band:
        notes.append(f"{no_band} of {len(tiles)} tasks rendered with no interpolation band "
                     "(neighbours agree)")
    shallow = sum(1 for t in tiles if _shallower(t.spec.max_depth, baseline))
    if shallow:
        limit = "unbounded depth" if baseline.unbounded else f"{baseline.max_depth} bounces"
        notes.append(f"{shallow} tasks rendered with less depth than the baseline's {limit}")
    task_spp: dict[str, int] = {}     # a task's samples over all its passes
    for t in tiles:
        task_spp[t.task_id] = task_spp.get(t.task_id, 0) + t.spec.spp
    fewer = [t for t, spp in task_spp.items() if spp < baseline.spp]
    if fewer:
        notes.append(sample_note(len(fewer), tiles, baseline.spp,
                                 analysis.image_width * analysis.image_height))
    return notes


def sample_note(fewer: int, tiles, baseline_spp: int, pixels: int) -> str:
    """The sample line: the share of the baseline's samples rendered and the share saved."""
    rendered = sum(t.spec.spp * t.spec.rect.size for t in tiles)
    total = baseline_spp * pixels
    share = rendered / total if total else 1.0
    return (f"{fewer} tasks rendered with fewer samples than the baseline's {baseline_spp}: "
            f"{100 * share:.0f}% of the baseline's samples rendered, "
            f"{100 * max(0.0, 1 - share):.0f}% saved")


def _biased(run, tiles) -> list[str]:
    """Why the image is biased (empty: every task unbiased, at the baseline's depth)."""
    baseline = run.baseline
    outlines = {t.task_id: t for t in run.analysis.tasks}
    shallow = [t for t in tiles if _shallower(t.spec.max_depth, baseline)
               and not outlines[t.task_id].background_only]
    notes = []
    if shallow:
        notes.append(f"{len(shallow)} tasks rendered with max_depth below the scene's "
                     f"{'unbounded depth' if baseline.unbounded else baseline.max_depth} "
                     "(paths cut: darker, no sample count removes it)")
    if any(t.spec.band > 0 for t in tiles):
        notes.append("tasks blended across interpolation bands")
    return notes


def work_report(run, composition, *, seconds: float) -> dict:
    analysis, progress = run.analysis, run.progress
    outlines = {t.task_id: t for t in analysis.tasks}
    tiles = [f.result for _, f in sorted(progress.done.items())]
    per_task = []
    for row, finished in sorted(progress.done.items(), key=lambda kv: kv[0].zfill(8)):
        tile = finished.result
        task_id, pass_index = split_row_id(row)
        outline, spec = outlines[task_id], tile.spec
        per_task.append({
            "task": task_id, "pass": pass_index, "agent": finished.agent,
            "reused": finished.reused,
            "rect": [spec.rect.x, spec.rect.y, spec.rect.width, spec.rect.height],
            "C": round(outline.complexity, 4), "Nd": round(outline.neighbour_difference, 4),
            "S": spec.rect.size, "Rl": tile.rl, "Ls": tile.ls, "Ibs": tile.ibs,
            "max_depth": spec.max_depth, "spp": spec.spp, "band": spec.band, "seed": spec.seed,
            "variant": spec.variant, "t_est": tile.t_est, "t_real": tile.t_real,
            # rules samples: the pass's seconds at the pilot's costs, and as the Master expected
            # them when it awarded it (at the speed measured by then)
            **dict(zip(("predicted_s", "planned_s"),
                       (round(x, 4) for x in getattr(run, "planned_s", {}).get(row, (0.0, 0.0))))),
            "attempts": progress.attempts.get(row, 0),
            "left_out": list(getattr(tile, "left_out", ())),
        })
    credits = {agent: {"credit": round(r.credit, 3), "finished": r.finished, "failed": r.failed,
                       "timed_out": r.timed_out}
               for agent, r in sorted(progress.ledger.records.items())}
    return {
        "work_id": run.work.work_id, "scene": run.work.scene_name,
        "image": [analysis.image_width, analysis.image_height],
        "level": run.work.level, "optimisation": run.work.optimisation.value,
        "baseline": {"spp": run.baseline.spp, "max_depth": run.baseline.max_depth},
        "tasks": len(analysis.tasks), "agents": sorted(run.agents | run.took_part), "vcp": run.vcp,
        "auction_rounds": run.rounds, "phases_seconds": run.phases, "total_seconds": seconds,
        "per_task": per_task, "credits": credits, "events": progress.events,
        "left_out": _left_out(analysis, tiles, run.baseline),
        **roulette_report(run),
        "rejected_tiles": [{"task": r.task_id, "reason": r.reason} for r in composition.rejected],
        "uncovered_pixels": composition.uncovered_pixels,
        **_render_path(run, composition, tiles),
    }


def _render_path(run, composition, tiles) -> dict:
    """The render path's figures: rule set, bias, composition, pilot, allocation, kernels."""
    allocation = getattr(run, "allocation", None)
    pilot = getattr(run, "pilot", None) is not None and run.by_samples
    return {
        "rules": run.work.rules.value,
        "biased": _biased(run, tiles),
        "composition": getattr(composition, "mode", "bands"),
        "band_seconds": round(getattr(composition, "band_seconds", 0.0), 4),
        "estimated_relmse": getattr(composition, "estimated_error", None),
        "time_budget": run.work.time_budget, "target_error": run.work.target_error,
        "pilot": {"spp": run.pilot_spp, "added": pilot, "tasks": len(run.profiles),
                  "seconds": sum(c.profile_seconds for c in run.profiles.values())
                  + getattr(run, "continuation_seconds", 0.0)}
        if run.pilot_spp else None,
        "allocation": None if allocation is None else {
            "estimated_relmse": allocation.estimated_error,
            "uniform_relmse": allocation.uniform_error, "seconds": allocation.seconds},
        "kernels": dict(sorted(run.kernels.items())),
        "top_up_passes": sum(1 for t in tiles if getattr(t, "pass_index", 0) > 0),
        "timeline": run.timeline.as_json() if hasattr(run, "timeline") else None,
        "rendered_samples": sum(t.spec.spp * t.spec.tile.size for t in tiles),
        # tasks of an integrator that splats to the film, rendered as samples of the whole image
        "split_by_samples": sum(1 for t in tiles
                                if any(n.startswith("split by samples") for n in t.left_out)),
    }


def roulette_report(run) -> dict:
    """Where roulette started in the work, the scene's own, and what the Analyst's probe
    measured (rules/roulette): {"roulette": {...}}, or {} under rules paper (the scene's)."""
    from magarro.rules.roulette import PROBE_MIN_SAMPLES, WAIT_MIN_S

    probed = run.analysis.roulette
    used = run.baseline.rr_depth
    if probed is None:
        if not run.by_samples:
            return {}
        return {"roulette": {
            "rr_depth": used, "own": run.analysis.baseline.rr_depth, "chosen": None,
            "max_depth": run.baseline.max_depth, "ratio": 1.0, "probe_seconds": 0.0,
            "why": "not probed before this work (no earlier work chose for this scene and "
                   f"depth; a work of {WAIT_MIN_S:g} s of --time or more, or without one of "
                   f"{PROBE_MIN_SAMPLES:,} pixel samples or more, has the Analyst probe beside "
                   "it, for the later works)",
            "candidates": []}}
    note = probed.why
    if probed.rr_depth != used:   # no choose-roulette answer before the prepare-scene
        note += f"; this work rendered at {used} (no choice before its agents warmed kernels)"
    return {"roulette": {
        "rr_depth": used, "own": probed.own, "chosen": probed.rr_depth,
        "max_depth": probed.max_depth, "ratio": round(probed.ratio, 4),
        "probe_seconds": round(probed.seconds, 3), "why": note,
        "candidates": [{"rr_depth": c.rr_depth, "variance": c.variance, "cost": c.cost}
                       for c in probed.candidates]}}
