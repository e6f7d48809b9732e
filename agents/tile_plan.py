"""What a render agent renders for an awarded task: its fuzzy rules' choice, minus what the task
does not need. Pure (the rule set's evaluation is pure computation); no SPADE, no Mitsuba.

    plan = plan_tile(task, outline, expert, scene_sha256=..., variant=...)
    plan.spec      -> the tile-spec: what the agent renders (spp, max_depth, band, seed, rr_depth,
                      sample weight over its rectangle grown by the band), and what lets anyone
                      render the tile again
    plan.left_out  -> what was left out, in words, for the report

The rules read C = the task's complexity, Nd = its neighbour difference, S = its size in pixels
and Op = the user's optimisation level (magarro.rules.expert), and lower the task's baseline's
depth and samples and choose the band (magarro.rules.render_settings, which reads the baseline
as it is sent, an unbounded -1 included). Then, from the task's outline
(the Analyst's importance pass, kept from the work-announcement):

- a background-only task (every camera ray leaves the scene) is rendered with depth 1: a ray
  that hits nothing gives the same value at any depth, so this loses nothing, at any level;
- in a scene with no mirror or glass anywhere (every task's specular fraction 0) no path needs
  depth for delta interactions: above level VS the depth is capped at `DIFFUSE_DEPTH` (beyond it
  Mitsuba continues paths only by Russian roulette); at VS nothing lossy is left out. A diffuse
  task in a scene that has glass elsewhere keeps its depth: its light arrives through that glass
  (caustics, reflections). Measured on `hetero` 96x72 at 256 spp: capping its diffuse pixels at
  depth 5 darkened them by 5% and raised their relMSE from 0.0021 to 0.0128;
- a task whose neighbours agree (neighbour difference 0) gets no band;
- a band is at most `MAX_BAND_FRACTION` of the task's shorter side (at least 1 pixel): the
  rules choose up to 16 px whatever the tile, and on 40x50-pixel tasks bands of 4-13 px made the
  agents render 2.2-2.9x the image's pixels (benchmarks); a band that wide buys no smoother
  seam than a narrower one (the seam tests pass at 4 px between 4 and 128 spp).
"""

from __future__ import annotations

from dataclasses import dataclass

from magarro.ontology.rendering import Level, RenderTask, TaskOutline, TileSpec
from magarro.rules.expert import Expert, TaskSituation

MAX_BAND_FRACTION = 0.1
DIFFUSE_DEPTH = 5          # camera ray + 4 diffuse bounces: Mitsuba's default rr_depth
DEFAULT_VARIANT = "llvm_ad_rgb"


@dataclass(frozen=True, kw_only=True)
class TilePlan:
    spec: TileSpec
    rl: Level | None
    ls: Level | None
    ibs: Level | None
    fired_rules: tuple[str, ...]
    left_out: tuple[str, ...]


def _level(label: str) -> Level | None:
    try:
        return Level(label)
    except ValueError:  # a rule file with other labels: the result carries none
        return None


def plan_tile(task: RenderTask, outline: TaskOutline | None, expert: Expert, *,
              scene_sha256: str, variant: str, scene_has_delta: bool = True) -> TilePlan:
    """The spec of `task` (see module docstring). `scene_has_delta`: some task of
    the work sees a mirror or glass (unknown counts as yes). ValueError for a task the rules
    cannot read (the engine refuses non-finite inputs)."""
    baseline = task.baseline
    situation = TaskSituation(complexity=task.complexity,
                              neighbour_difference=task.neighbour_difference,
                              size_px=float(task.rect.size), optimisation=task.optimisation.value)
    chosen = expert.choose(situation, baseline)
    depth, band, left_out = chosen.max_depth, chosen.band_px, []
    if outline is not None and outline.background_only:
        if depth != 1:
            left_out.append(f"depth {depth} -> 1: the task sees only background")
        depth = 1
    elif (not scene_has_delta and outline is not None and outline.specular_fraction == 0.0
          and task.optimisation is not Level.VS and (depth == -1 or depth > DIFFUSE_DEPTH)):
        left_out.append(f"depth {depth} -> {DIFFUSE_DEPTH}: no mirror or glass in the scene")
        depth = DIFFUSE_DEPTH
    if task.neighbour_difference == 0.0 and band > 0:
        left_out.append(f"band {band} -> 0: the neighbours agree")
        band = 0
    widest = max(1, int(MAX_BAND_FRACTION * min(task.rect.width, task.rect.height)))
    if band > widest:
        left_out.append(f"band {band} -> {widest}: at most {MAX_BAND_FRACTION:.0%} of the "
                        "task's shorter side")
        band = widest
    rr = min(baseline.rr_depth, depth) if depth > 0 else baseline.rr_depth
    spec = TileSpec(scene_sha256=scene_sha256, image_width=task.image_width,
                    image_height=task.image_height, rect=task.rect, band=band, spp=chosen.spp,
                    max_depth=depth, seed=task.seed, variant=variant or DEFAULT_VARIANT,
                    rr_depth=rr)
    labels = dict(chosen.evaluation.labels)
    return TilePlan(spec=spec, rl=_level(labels.get("Rl", "")),
                    ls=_level(labels.get("Ls", "")), ibs=_level(labels.get("Ibs", "")),
                    fired_rules=chosen.fired_rules, left_out=tuple(left_out))


def baseline_spec(task: RenderTask, *, scene_sha256: str, variant: str) -> TileSpec:
    """The spec of `task` at its baseline settings (for a failure before any plan was made)."""
    return TileSpec(scene_sha256=scene_sha256, image_width=task.image_width,
                    image_height=task.image_height, rect=task.rect, spp=task.baseline.spp,
                    max_depth=task.baseline.max_depth, seed=task.seed,
                    variant=variant or DEFAULT_VARIANT)


def plan_samples(task: RenderTask, outline: TaskOutline | None, *, scene_sha256: str,
                 variant: str) -> TilePlan:
    """Rules `samples`: the Master's allocation (`task.spp`) at the baseline's depth and the
    scene's roulette, no band (the sums add exactly). The depth is never cut, not even for a
    background-only task: a path whose camera ray leaves the scene ends there at any depth, so
    depth 1 would save nothing and cost a second kernel (0.4-1.7 s to compile here)."""
    if task.spp is None:
        raise ValueError(f"task {task.task_id}: no allocated samples (rules samples need them)")
    depth, left_out = task.baseline.max_depth, []
    rr = task.baseline.rr_depth
    spec = TileSpec(scene_sha256=scene_sha256, image_width=task.image_width,
                    image_height=task.image_height, rect=task.rect, band=0, spp=task.spp,
                    max_depth=depth, seed=task.seed, variant=variant or DEFAULT_VARIANT,
                    rr_depth=rr, sample_weight=task.sample_weight, sample_map=task.sample_map)
    return TilePlan(spec=spec, rl=None, ls=None, ibs=None, fired_rules=(),
                    left_out=tuple(left_out))
