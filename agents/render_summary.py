"""The readable side of a render's report: what `OUT.txt` and the end of `magarro render` say."""

from __future__ import annotations

from magarro.agents.work_settings import depth_text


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
    roulette = report.get("roulette")
    if roulette:
        lines.append(roulette_line(roulette))
    base = report.get("baseline") or {}
    if "integrator" in base:
        lines.append(f"baseline: {base['spp']} spp, {depth_text(base['max_depth'])}, rr_depth "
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


def roulette_line(roulette: dict) -> str:
    """"Russian roulette from depth X (the scene's: Y): ..." with the probe's figures."""
    def depth(rr: int) -> str:
        return "none" if rr > roulette["max_depth"] > 0 else str(rr)

    measured = ", ".join(f"rr {depth(c['rr_depth'])}: variance {c['variance']:.3g}, cost "
                         f"{c['cost']:.3g}" for c in roulette.get("candidates", ()))
    start = ("no Russian roulette" if depth(roulette["rr_depth"]) == "none"
             else f"Russian roulette from depth {roulette['rr_depth']}")
    return (f"{start} (the scene's: {roulette['own']}): {roulette['why']}"
            + (f"; measured {measured}" if measured else "")
            + (f" (probe {roulette['probe_seconds']:.2f}s)" if roulette.get("probe_seconds")
               else ""))
