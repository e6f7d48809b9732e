"""One work's timeline: what each agent did when, as the Master saw it (no I/O).

Overhead is attributed, not guessed: every second of the work's wall time on every agent is
one of

- `prepare`: from prepare-scene sent to its answer (fetch, unpack and load the scene, build the
  kernel; beside the analysis), less its `pilot_render` when it rendered a band of the
  whole-image pilot (rules samples); the pilot's continuation is a second such interval;
- `pilot`: from the work-announcement sent to its profile-report, of which `pilot_render` is
  the pilot's own render time (the rest: waiting for the lock, load, upload, Blackboard writes);
- `task`: from an award sent to its result taken, of which `render` is the agent's T_real (the
  rest: accept, upload, the Master's fetch and check of the sums);
- `idle`: none of these, between the work's start and the end of its rendering phase.

Intervals of one agent may overlap (an award sent while the pilot's continuation still renders:
the task waits for it): each second counts once, in the interval that began first. The Master's
own phases (analysis, composition, shipping) are intervals of `master`. Times are seconds since
the work started (perf_counter).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field


@dataclass
class Interval:
    what: str                 # prepare, pilot, task
    start: float
    end: float | None = None
    busy: float = 0.0         # the agent's own render seconds inside (pilot or T_real)
    label: str = ""           # the task's row id, an outcome


@dataclass
class WorkTimeline:
    started: float = field(default_factory=time.perf_counter)
    agents: dict[str, list[Interval]] = field(default_factory=dict)
    master: list[Interval] = field(default_factory=list)
    rendering_end: float | None = None

    def now(self) -> float:
        return time.perf_counter() - self.started

    def begin(self, agent: str, what: str, label: str = "") -> Interval:
        interval = Interval(what=what, start=self.now(), label=label)
        self.agents.setdefault(agent, []).append(interval)
        return interval

    def end(self, agent: str, what: str, *, busy: float = 0.0, label: str | None = None,
            outcome: str = "") -> None:
        """Closes the agent's open interval of `what` (with this label, when given)."""
        for interval in reversed(self.agents.get(agent, [])):
            if interval.end is None and interval.what == what and \
                    (label is None or interval.label == label):
                interval.end = self.now()
                interval.busy = max(0.0, busy)
                if outcome:
                    interval.label = f"{interval.label} {outcome}".strip()
                return

    def task_done(self, agent: str, row: str, t_real: float) -> None:
        self.end(agent, "task", busy=t_real, label=row)

    def phase(self, what: str, start: float, end: float | None = None) -> None:
        """A phase of the Master (`start`, `end`: perf_counter values)."""
        end = time.perf_counter() if end is None else end
        self.master.append(Interval(what=what, start=start - self.started,
                                    end=end - self.started))

    def breakdown(self, end: float | None = None) -> dict[str, dict[str, float]]:
        """Seconds per agent and kind up to `end` (default: the rendering phase's end, else
        now): prepare, pilot_render, pilot_other, render, task_other, idle."""
        end = end if end is not None else (self.rendering_end or self.now())
        out = {}
        for agent, intervals in sorted(self.agents.items()):
            kinds = dict.fromkeys(("prepare", "pilot_render", "pilot_other", "render",
                                   "task_other"), 0.0)
            covered = []
            reach = float("-inf")
            for i in sorted(intervals, key=lambda i: i.start):
                stop = min(end, i.end if i.end is not None else end)
                # each second once: an interval that begins inside an earlier one (an award
                # sent while the pilot's continuation renders) counts from where that ended
                start = max(i.start, reach)
                if stop <= start:
                    continue
                reach = max(reach, stop)
                span = stop - start
                if i.what == "prepare":   # its busy seconds: the whole-image pilot's band
                    kinds["pilot_render"] += min(i.busy, span)
                    kinds["prepare"] += span - min(i.busy, span)
                elif i.what == "pilot":
                    kinds["pilot_render"] += min(i.busy, span)
                    kinds["pilot_other"] += span - min(i.busy, span)
                else:
                    kinds["render"] += min(i.busy, span)
                    kinds["task_other"] += span - min(i.busy, span)
                covered.append((start, stop))
            kinds["idle"] = max(0.0, end - _union(covered))
            out[agent] = {k: round(v, 3) for k, v in kinds.items()}
        return out

    def as_json(self) -> dict:
        def rows(intervals):
            return [{"what": i.what, "label": i.label, "start": round(i.start, 3),
                     "end": None if i.end is None else round(i.end, 3),
                     "busy": round(i.busy, 3)} for i in intervals]
        return {"agents": {a: rows(v) for a, v in sorted(self.agents.items())},
                "master": rows(self.master),
                "rendering_end": None if self.rendering_end is None
                else round(self.rendering_end, 3),
                "breakdown": self.breakdown()}


def _union(spans: list[tuple[float, float]]) -> float:
    """Length of the union of intervals (prepare overlaps the pilot's wait for the scene)."""
    total, reach = 0.0, float("-inf")
    for start, stop in sorted(spans):
        if stop <= reach:
            continue
        total += stop - max(start, reach)
        reach = stop
    return total
