"""Top-up passes (rules `samples` with `--time`): no agent idle before the deadline. Pure.

When an agent is free and no task is open, the time it has left until the deadline renders
another pass of the task where more samples lower the image's error most per second. Task i
(p_i pixels, v_i the relative variance of one sample, c_i the seconds of one sample of one
pixel, n_i samples per pixel so far, in flight included) adds p_i v_i / n_i to the error
(rules/sample_allocation), so one more sample per pixel removes p_i v_i / n_i^2 for p_i c_i
seconds: the task to top up is the one with the largest v_i / (n_i^2 c_i).

Its pass is sized to end by the deadline, but no bigger than what brings the task's gain per
second down to the next best task's: beyond that point a pass of the other task pays more
(n' = n_i sqrt(g_i / g_next), g = v / (n^2 c)). A pass shorter than `MIN_PASS_S` is not worth
its fixed cost (an auction round, a pass launch, an upload: 0.1 s a pass measured at 320x240),
and with less than two such passes left the pass takes all the time left.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Collection, Mapping

from magarro.rules.sample_allocation import MAX_FACTOR, TaskFigures

MIN_PASS_S = 1.0          # a top-up shorter than this, with more time left, is grown to this
# Less time than this left: no top-up at all. A pass has a fixed cost beyond its samples
# (launch, the full-size block read back): on the loaded 2 cores a last pass of 4 spp planned
# at 0.28 s took 0.41 s and one of 8 spp planned at 0.73 s took 0.92 s (hetero, 640x480), so a
# pass is sized to the time left less PASS_FIXED_S, and one under 0.5 s is not worth it.
LAST_PASS_MIN_S = 0.5
PASS_FIXED_S = 0.1
# The tasks are planned to end this long before the deadline; top-ups fill it, sized at the
# speed measured by then: a task planned at the start of a load change overran a 15 s budget
# by 1 s, a 1-2 s pass planned at the end misses by a fraction of that.
ENDGAME_S = 2 * MIN_PASS_S
# Top-ups are sized at each task's own measured speed: the costs are the Analyst's map's,
# calibrated over all tasks, and on hetero (640x480, 64 spp) a task's T_real over its predicted
# seconds ranged 0.25-2.3x (tasks 0-3, the top row, 1.1-2.3x; the others 0.25-0.9x). The
# auction awards those tasks last and the top-ups then go to them (their few samples make
# v / (n^2 c) the largest): at the work's mean speed (0.5-0.9) a top-up ran 1.6-2x its plan and
# the work ended at 1.03-1.04x its budget. So a task with no pass finished and one rendering
# gets no top-up until that pass measures it, and a top-up is sized at the task's own passes'
# T_real over their predicted seconds, with TASK_SPEED_PRIOR_S seconds of the mean speed
# (small: the last tasks' first passes are 0.25-0.45 s predicted; a pass's fixed cost, 30-50
# ms, errs towards a smaller top-up, ending early rather than late).
TASK_SPEED_PRIOR_S = 0.1


@dataclass(frozen=True, kw_only=True)
class TopUp:
    task_id: str
    spp: int              # samples per pixel of the pass
    seconds: float        # its predicted agent seconds (at the measured speed)


def measured_figures(figures: Mapping[str, TaskFigures],
                     measured: Mapping[str, tuple[float, float]], *, speed: float,
                     rendering: Collection[str] = ()) -> dict[str, TaskFigures]:
    """The tasks a top-up may go to, each with its cost per sample as its own passes measured
    it: `measured` maps a task to (its finished passes' T_real, their predicted seconds at the
    pilot's costs), summed; a task with none is at the work's `speed`, unless one of its passes
    is `rendering`: then it is left out until that pass measures it. Costs stay within 4x of
    the pilot's either way."""
    if not (math.isfinite(speed) and speed > 0):
        raise ValueError(f"speed must be finite and > 0, got {speed}")
    out = {}
    for task_id, figure in figures.items():
        if task_id not in measured and task_id in rendering:
            continue
        real, predicted = measured.get(task_id, (0.0, 0.0))
        ratio = (max(0.0, real) + speed * TASK_SPEED_PRIOR_S) / (max(0.0, predicted)
                                                                 + TASK_SPEED_PRIOR_S)
        out[task_id] = dataclasses.replace(figure, cost=figure.cost * min(4.0, max(0.25, ratio)))
    return out


def gain_per_second(figure: TaskFigures, spp_so_far: float) -> float:
    """Error removed per agent second by one more sample per pixel of the task."""
    n = max(spp_so_far, 1.0)
    return figure.variance / (n * n * max(figure.cost, 1e-15))


def choose_top_up(figures: Mapping[str, TaskFigures], spp_so_far: Mapping[str, float], *,
                  seconds_left: float, speed: float, baseline_spp: int) -> TopUp | None:
    """The pass one free agent renders in its `seconds_left` (agent seconds to the deadline,
    reserve taken off), or None when no pass fits or pays. `speed`: measured over predicted
    seconds so far (costs are the pilot's)."""
    if not (math.isfinite(speed) and speed > 0):
        raise ValueError(f"speed must be finite and > 0, got {speed}")
    if seconds_left < LAST_PASS_MIN_S:
        return None
    cap = MAX_FACTOR * baseline_spp
    ranked = sorted(((gain_per_second(f, spp_so_far.get(t, 0)), t) for t, f in figures.items()
                     if spp_so_far.get(t, 0) < cap and f.variance > 0),
                    key=lambda gt: (-gt[0], gt[1]))
    if not ranked:
        return None
    best_gain, task_id = ranked[0]
    figure, n = figures[task_id], max(1.0, float(spp_so_far.get(task_id, 0)))
    per_spp = figure.pixels * figure.cost * speed      # agent seconds of one sample per pixel
    fits = (seconds_left - PASS_FIXED_S) / per_spp
    if len(ranked) > 1 and ranked[1][0] > 0:
        worth = n * math.sqrt(best_gain / ranked[1][0]) - n
    else:
        worth = fits
    # At least MIN_PASS_S of rendering, at most what fits before the deadline and the per-task
    # cap; with less than two such passes left, all of it (a shorter pass after this one would
    # cost its fixed overhead for little).
    wanted = max(worth, MIN_PASS_S / per_spp)
    if seconds_left < 2 * MIN_PASS_S:
        wanted = fits
    spp = int(min(wanted, fits, cap - n))
    if spp < 1:
        return None
    return TopUp(task_id=task_id, spp=spp, seconds=spp * per_spp)
