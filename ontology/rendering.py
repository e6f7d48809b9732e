"""The `magarro-rendering` ontology: works, tasks, auctions, tiles and blobs of MAgarRO.

Terms are JSON objects of the platform's content language (`magarro.ontology.language`), tagged by
`"@type"` in kebab-case, with kebab-case fields; the schema, with the performative each term
travels in, is docs/ontology-rendering.md. In brief:

| conversation | performative: term |
|---|---|
| user -> Master, fipa-request | request: `work-request`; inform: `work-result`; failure: `work-failed` |
| Master -> Analyst, fipa-request | request: `choose-roulette`; inform: `roulette` |
| Master -> Analyst, fipa-request | request: `analyse-scene`; inform: `analysis` |
| Master -> render agents, fipa-request | request: `prepare-scene` (load it, build its kernel); inform: the same |
| Master -> render agents, fipa-request | request: `work-announcement` (scene, image size, task outlines); inform: `profile-report` |
| Master <-> render agents, fipa-contract-net | cfp: `call-for-bids`; propose: `bid`; accept-proposal: `render-task`; reject-proposal: the `bid` back; inform: `tile-result`; failure: `task-failed` |
| anyone -> Model Repository, fipa-query | query-ref: `repository-query`; inform: `repository-info` |

Large payloads (scenes, tiles, images, reports) never travel in ACL: a `blob-ref` names them by
URL, SHA-256 and size, and the receiver checks the digest of what it fetched.

A scene's baseline (samples, depth, roulette) travels as one `baseline` term
(`magarro.ontology.baseline`) and every rectangle as one `rectangle` term
(`magarro.ontology.rectangle`). These terms, `tile-spec` and `task-outline` are also the model of
the render core and the rules, which import them from here (one class per concept). Every
`tile-result` and `task-failed` carries a `tile-spec`: everything needed to render that
tile again (scene digest, image size, rectangle, band, samples, depth, seed, variant).

Ranges are checked on decode (a value out of range is a `ContentError` naming the field); terms
built in Python are checked by `check(term)`, which encodes and decodes them once.
"""

from __future__ import annotations

from enum import StrEnum
from typing import Annotated

from msgspec import Meta

from magarro.ontology.language import Ontology, Term, register_ontology
from magarro.ontology.rectangle import Extent, Pixels, Rectangle
from magarro.ontology.baseline import Baseline

ONTOLOGY_NAME = "magarro-rendering"

Sha256 = Annotated[str, Meta(pattern=r"^[0-9a-f]{64}$")]
Url = Annotated[str, Meta(pattern=r"^https?://[^\s]+$", max_length=2048)]
Id = Annotated[str, Meta(pattern=r"^[A-Za-z0-9][A-Za-z0-9._:-]{0,127}$")]
Bytes = Annotated[int, Meta(ge=0, le=1 << 40)]
Samples = Annotated[int, Meta(ge=1, le=1 << 20)]
Depth = Annotated[int, Meta(ge=-1, le=1024)]     # Mitsuba's max_depth; -1 is unbounded
Seed = Annotated[int, Meta(ge=0, le=2**32 - 1)]  # Mitsuba seeds are 32-bit
Seconds = Annotated[float, Meta(gt=0, le=1e7)]
Unit = Annotated[float, Meta(ge=0, le=1)]        # complexity (a ratio), neighbour difference
Variant = Annotated[str, Meta(pattern=r"^(scalar|llvm|cuda)_[a-z_]+$")]
Ratio = Annotated[float, Meta(ge=0, le=1e12)]     # a non-negative figure (variance, error)
Kernels = Annotated[int, Meta(ge=0, le=1 << 20)]
RrDepth = Annotated[int, Meta(ge=1, le=1025)]   # where roulette starts; 1025: none at depth 1024
PassIndex = Annotated[int, Meta(ge=0, le=4096)]   # 0: the task's first pass; k > 0: a top-up
Text = Annotated[str, Meta(max_length=4096)]
MAX_TASKS = 256  # a work of 256 tasks announces in about 46 KB, under the 64 KiB ACL limit


class Rules(StrEnum):
    """Which rules decide the render settings (a work-request's `rules`; the fuzzy rule file
    that `paper` evaluates is `magarro.rules.rule_file.RuleSet`). `samples`: the Master
    allocates samples per task from the pilot (error-minimal for the budget), depth and roulette
    stay the scene's (unbiased); `paper`: each agent's fuzzy rules lower samples and depth and
    choose bands (the paper's, biased)."""

    SAMPLES = "samples"
    PAPER = "paper"


class Level(StrEnum):
    """The linguistic labels of the fuzzy variables (and of the user's optimisation level)."""

    VS = "VS"
    S = "S"
    N = "N"
    B = "B"
    VB = "VB"


class _Value(Term, omit_defaults=True, kw_only=True):
    """Terms of this ontology leave out fields at their default value on the wire. msgspec does
    not inherit `kw_only`: each term class repeats it, so no term takes positional arguments."""


class BlobRef(_Value, tag="blob-ref", kw_only=True):
    """A blob in the Model Repository: fetch `url`, check `size` bytes hashing to `sha256`."""

    url: Url
    sha256: Sha256
    size: Bytes


def _check_fits(rect: Rectangle, width: int, height: int, what: str) -> None:
    if not rect.fits(width, height):
        raise ValueError(f"{what} {rect.x},{rect.y} {rect.width}x{rect.height} lies outside the "
                         f"{width}x{height} image")


class SampleMap(_Value, tag="sample-map", kw_only=True):
    """Samples per pixel of each block of `block` x `block` pixels of a task's rectangle, row by
    row, anchored at its corner (the last row and column cut by its edge): render/sample_map.
    Decided by the Master before the pass (from the pilot), so no sample chooses its weight."""

    block: Annotated[int, Meta(ge=1, le=65_536)]
    rows: Extent
    columns: Extent
    counts: Annotated[tuple[Annotated[int, Meta(ge=2, le=1 << 20)], ...], Meta(max_length=4096)]

    def __post_init__(self) -> None:
        _check_grid(self, len(self.counts), "a sample map", "counts")

    def fits(self, rect: "Rectangle") -> bool:
        return _grid_fits(self, rect)


class CostMap(_Value, tag="cost-map", kw_only=True):
    """The Analyst's cost of a sample per block of `block` x `block` pixels of a task's
    rectangle, in percent of the task's own (pixel-weighted mean 100), laid out as a sample
    map's counts (its block a multiple of the sample map's): the Master's sample map puts
    samples where v / c is high, c from here."""

    block: Annotated[int, Meta(ge=1, le=65_536)]
    rows: Extent
    columns: Extent
    costs: Annotated[tuple[Annotated[int, Meta(ge=1, le=1_000_000)], ...], Meta(max_length=4096)]

    def __post_init__(self) -> None:
        _check_grid(self, len(self.costs), "a cost map", "costs")

    def fits(self, rect: "Rectangle") -> bool:
        return _grid_fits(self, rect)


def _check_grid(grid, values: int, what: str, unit: str) -> None:
    if values != grid.rows * grid.columns:
        raise ValueError(f"{what} of {grid.rows}x{grid.columns} blocks has {values} {unit}")


def _grid_fits(grid, rect: "Rectangle") -> bool:
    """Whether a grid of `grid.block`-pixel blocks covers `rect` (the last row and column cut)."""
    return (grid.rows == -(-rect.height // grid.block)
            and grid.columns == -(-rect.width // grid.block))


def _check_map(sample_map: SampleMap | None, rect: "Rectangle", what: str) -> None:
    if sample_map is not None and not sample_map.fits(rect):
        raise ValueError(f"{what}: a sample map of {sample_map.rows}x{sample_map.columns} "
                         f"blocks of {sample_map.block} px does not fit its "
                         f"{rect.width}x{rect.height} rectangle")


class TileSpec(_Value, tag="tile-spec", kw_only=True):
    """Everything needed to render one tile again, bit for bit on the same variant."""

    scene_sha256: Sha256
    image_width: Extent
    image_height: Extent
    rect: Rectangle          # the task's own rectangle
    band: Pixels = 0         # interpolation band: the tile rendered is `rect` grown by it
    spp: Samples
    max_depth: Depth
    seed: Seed
    variant: Variant
    rr_depth: Annotated[int, Meta(ge=0, le=1024)] = 0   # where Russian roulette starts (0: the scene's)
    sample_weight: Annotated[float, Meta(gt=0, le=1e6)] = 1.0   # each sample's splat is scaled by it
    sample_map: SampleMap | None = None   # samples per block (None: `spp` for every pixel)

    def __post_init__(self) -> None:
        _check_fits(self.rect, self.image_width, self.image_height, "rectangle")
        _check_map(self.sample_map, self.rect, "tile spec")
        if self.max_depth == 0:
            raise ValueError("a tile's max_depth must be >= 1 (or -1, unbounded), got 0")

    @property
    def tile(self) -> Rectangle:
        """The film crop actually rendered."""
        return self.rect.grown(self.band, self.image_width, self.image_height)

    def describe(self) -> str:
        r, t = self.rect, self.tile
        return (f"scene {self.scene_sha256[:12]} image {self.image_width}x{self.image_height} "
                f"rect {r.x},{r.y} {r.width}x{r.height} band {self.band} (crop {t.x},{t.y} "
                f"{t.width}x{t.height}) spp {self.spp} max_depth {self.max_depth} "
                f"seed {self.seed} variant {self.variant}")


class TaskOutline(_Value, tag="task-outline", kw_only=True):
    """One task as the Analyst made it: what the fuzzy rules read (C, Nd, S), and what the
    importance pass saw of it, so that an agent leaves out what the task does not need.

    `complexity` is a ratio: the task's cost per pixel over the image's mean, squashed to [0, 1]
    (r / (1 + r), 0.5: an average task; `magarro.render.partition.squash`). `cost` is seconds: the
    predicted seconds at the baseline samples on the Analyst's machine. `specular_fraction`: share of its camera rays that
    hit a mirror or glass (0: no depth beyond direct light is needed for delta paths).
    `cost_map`: the cost of a sample per block, relative to the task's (render/block_cost).
    """

    task_id: Id
    rect: Rectangle
    complexity: Unit
    neighbour_difference: Unit = 0.0
    cost: Annotated[float, Meta(ge=0, le=1e7)] = 0.0
    background_only: bool = False
    specular_fraction: Unit = 1.0
    uniform: bool = False
    cost_map: CostMap | None = None

    def __post_init__(self) -> None:
        if self.cost_map is not None and not self.cost_map.fits(self.rect):
            raise ValueError(f"task {self.task_id}: a cost map of {self.cost_map.rows}x"
                             f"{self.cost_map.columns} blocks of {self.cost_map.block} px does "
                             f"not fit its {self.rect.width}x{self.rect.height} rectangle")


Tag = Annotated[str, Meta(pattern=r"^[a-z0-9][a-z0-9._-]{0,31}$")]
Backend = Annotated[str, Meta(pattern=r"^(scalar|llvm|cuda)(_[a-z_]+)?$")]


class Requirement(_Value, tag="requirement", kw_only=True):
    """What a work asks of the agents that render it: every tag, and a variant (a backend such
    as `llvm`, or a full name such as `llvm_ad_rgb`). Agents that do not match get no cfp."""

    tags: Annotated[tuple[Tag, ...], Meta(max_length=16)] = ()
    variant: Backend | None = None


class Capabilities(_Value, tag="capabilities", kw_only=True):
    """What a render agent can do, as it advertises it in its DF service description."""

    variant: Variant
    cores: Annotated[int, Meta(ge=1, le=4096)]
    memory_gib: Annotated[float, Meta(ge=0, le=1 << 20)]
    tags: Annotated[tuple[Tag, ...], Meta(max_length=16)] = ()


class WorkRequest(_Value, tag="work-request", kw_only=True):
    """The user's request to the Master: render `scene` (already in the Repository)."""

    work_id: Id
    scene: BlobRef
    scene_name: Text = ""
    level: Annotated[int, Meta(ge=1, le=3)] = 1
    tasks: Annotated[int, Meta(ge=1, le=MAX_TASKS)] = 16   # about how many tasks to make
    optimisation: Level = Level.VS
    spp: Samples | None = None          # None: the scene's own (unoptimised) settings
    max_depth: Depth | None = None
    reference: BlobRef | None = None     # an image to report the error against
    variant: Variant | None = None       # None: each agent's default
    rules: Rules = Rules.SAMPLES
    time_budget: Seconds | None = None   # wall seconds from the request to the image
    target_error: Annotated[float, Meta(gt=0, le=1e3)] | None = None  # estimated relMSE to reach
    requires: Requirement | None = None   # None: any render agent


class WorkAnnouncement(_Value, tag="work-announcement", kw_only=True):
    """Master -> render agents: a new work to fetch and profile (workflow step 4)."""

    work_id: Id
    scene: BlobRef
    image_width: Extent
    image_height: Extent
    baseline: Baseline                   # the work's: the scene's with the request's overrides
    optimisation: Level
    tasks: Annotated[tuple[TaskOutline, ...], Meta(max_length=MAX_TASKS)]
    profile: Annotated[tuple[Id, ...], Meta(max_length=MAX_TASKS)] = ()  # tasks this agent profiles
    variant: Variant | None = None
    pilot_spp: Samples | None = None     # samples per pixel of each profiled task's pilot pass

    def __post_init__(self) -> None:
        for task in self.tasks:
            _check_fits(task.rect, self.image_width, self.image_height, f"task {task.task_id}")


class PrepareScene(_Value, tag="prepare-scene", kw_only=True):
    """Master -> render agents (fipa-request), sent with the work-request, before the analysis:
    fetch and load the scene and build its kernel now, so that it overlaps the Analyst's work;
    inform (the same term) when done. Optional: a work-announcement loads whatever is missing.

    With `pilot_parts` > 0 (rules samples) the agent also renders the work's pilot on its share
    of the image, the stripes of rows `pilot_index` of `pilot_parts` (agents/pilot_plan's
    `pilot_stripes`), at `pilot_spp` samples per pixel (None: agents/pilot_plan's
    `pilot_samples` of the scene's baseline), and informs a `profile-report` with the sums and
    `pilot_seconds` instead: the pilot overlaps the analysis too. `pilot_pass` 1 asks for the
    pilot's continuation: the same stripes again with their own seed (more samples of the same
    uniform pass), rendered while the Master plans from pass 0."""

    work_id: Id
    scene: BlobRef
    max_depth: Depth | None = None     # None: the scene's own
    rr_depth: RrDepth | None = None    # None: the scene's own (else the Analyst's earlier choice)
    variant: Variant | None = None
    pilot_index: Annotated[int, Meta(ge=0, le=MAX_TASKS)] = 0
    pilot_parts: Annotated[int, Meta(ge=0, le=MAX_TASKS)] = 0
    pilot_spp: Samples | None = None
    pilot_pass: Annotated[int, Meta(ge=0, le=1)] = 0


class TaskCost(_Value, tag="task-cost", kw_only=True):
    """A profiled task: its cost in reference seconds (what a V_cp = 1 agent would take at the
    baseline settings), measured from its pilot pass (1-2% of the baseline samples, through the
    same kernel as the final render; those samples are kept in the image)."""

    task_id: Id
    cost: Seconds
    profile_seconds: Seconds
    profile_spp: Samples


class ProfileReport(_Value, tag="profile-report", kw_only=True):
    """A render agent's answer to a work-announcement: the scene is loaded, these are its costs.

    `pilot`: the sample sums (float32 `.npy`, (h, w, 8): R, G, B, weight of all samples, then
    of the odd samples) of its pilot passes over `pilot_region`, `pilot_spp` samples per pixel of
    each profiled task; the Master adds them into the image and reads each task's variance from
    the difference of the two halves.
    `kernels`: kernels this agent compiled for the work so far."""

    work_id: Id
    costs: Annotated[tuple[TaskCost, ...], Meta(max_length=MAX_TASKS)] = ()
    vcp: Annotated[float, Meta(gt=0, le=1e6)] = 1.0
    pilot: BlobRef | None = None
    pilot_region: Rectangle | None = None
    pilot_spp: Samples | None = None
    kernels: Kernels = 0
    pilot_seconds: Seconds | None = None   # a prepare-scene's pilot: its rendering seconds


class AnalyseScene(_Value, tag="analyse-scene", kw_only=True):
    """Master -> Analyst (fipa-request): importance map and partition of a scene; with
    `probe_roulette` also the roulette choice made for the work's `max_depth` (None: the
    scene's own) by a choose-roulette, if any (the analysis never probes)."""

    work_id: Id
    scene: BlobRef
    level: Annotated[int, Meta(ge=1, le=3)] = 3
    tasks: Annotated[int, Meta(ge=1, le=MAX_TASKS)] = 16
    min_size: Annotated[int, Meta(ge=1, le=4096)] = 8
    variant: Variant | None = None
    max_depth: Depth | None = None
    probe_roulette: bool = False


class ChooseRoulette(_Value, tag="choose-roulette", kw_only=True):
    """Master -> Analyst (fipa-request), before the prepare-scene: where Russian roulette should
    start in a work of `scene` at `max_depth` (None: the scene's own); inform: `roulette`. The
    agents warm their kernels and render the pilot at the answer, so a work's kernels are its
    own (at most 2 an agent); the Analyst keeps the answer per package, variant and depth.
    `probe` false: answer only a choice already made (failure otherwise, at once): a short
    work does not wait for a probe. `min_samples` > 0: probe only a work of at least that many
    pixel samples (the scene's pixels x `spp`, None: its own), else as without `probe` (a work
    without a time budget is as long as its samples)."""

    work_id: Id
    scene: BlobRef
    variant: Variant | None = None
    max_depth: Depth | None = None
    probe: bool = True
    spp: Samples | None = None
    min_samples: Annotated[int, Meta(ge=0, le=1 << 62)] = 0


class RouletteCandidate(_Value, tag="roulette-candidate", kw_only=True):
    """One rr_depth the Analyst's probe rendered: relative variance of one sample and its cost
    (weighted ray queries of one sample, render/path_cost), render/roulette."""

    rr_depth: RrDepth
    variance: Ratio
    cost: Ratio


class Roulette(_Value, tag="roulette", kw_only=True):
    """Where Russian roulette starts in the work (rules/roulette.choose): `rr_depth`, chosen
    among `candidates` by variance x cost, the scene's own (`own`) unless another was better
    by the margin; `ratio` the chosen one's variance x cost over the scene's own."""

    rr_depth: RrDepth
    own: RrDepth
    max_depth: Depth
    ratio: Annotated[float, Meta(gt=0, le=1e6)] = 1.0
    candidates: Annotated[tuple[RouletteCandidate, ...], Meta(max_length=8)] = ()
    why: Text = ""
    seconds: Annotated[float, Meta(ge=0, le=1e7)] = 0.0   # the probe's (0: cached)

    def __post_init__(self) -> None:
        depths = {c.rr_depth for c in self.candidates}
        if self.candidates and not {self.rr_depth, self.own} <= depths:
            raise ValueError(f"roulette from {self.rr_depth} (the scene's {self.own}) is not "
                             f"among the candidates probed {sorted(depths)}")


class Analysis(_Value, tag="analysis", kw_only=True):
    """The Analyst's answer: the tasks, and what the partition left out, in words."""

    work_id: Id
    image_width: Extent
    image_height: Extent
    baseline: Baseline                   # the scene's own (no override applied)
    tasks: Annotated[tuple[TaskOutline, ...], Meta(max_length=MAX_TASKS)]
    left_out: Annotated[tuple[Text, ...], Meta(max_length=64)] = ()
    seconds: Annotated[float, Meta(ge=0, le=1e7)] = 0.0
    roulette: Roulette | None = None     # asked for (probe-roulette) and probed; None: not


class OpenTask(_Value, tag="open-task", kw_only=True):
    """A task up for auction (the one open-task of the cfp and of `magarro.agents.auction`)."""

    task_id: Id
    complexity: Unit
    t_est: Seconds | None = None        # from the Blackboard, when profiled


class CallForBids(_Value, tag="call-for-bids", kw_only=True):
    """The CFP of one auction round: the open tasks of a work."""

    work_id: Id
    tasks: Annotated[tuple[OpenTask, ...], Meta(max_length=MAX_TASKS)]


class BidChoice(_Value, tag="bid-choice", kw_only=True):
    task_id: Id
    t_est: Seconds | None = None        # this agent's estimate for the task


class Bid(_Value, tag="bid", kw_only=True):
    """A render agent's proposal: the tasks it would take, most complex first. The bidder is
    the message's sender."""

    work_id: Id
    choices: Annotated[tuple[BidChoice, ...], Meta(min_length=1, max_length=MAX_TASKS)]
    capacity: Annotated[int, Meta(ge=1, le=64)] = 1

    def estimate(self, task_id: str) -> float | None:
        """The bidder's seconds for `task_id`, None when it gave none (or did not bid for it)."""
        return next((c.t_est for c in self.choices if c.task_id == task_id), None)


class RenderTask(_Value, tag="render-task", kw_only=True):
    """The task awarded (accept-proposal): what the agent needs to choose Rl, Ls, Ibs and render.

    `baseline` holds the work's unoptimised settings (the request's overrides applied); the
    agent's rules lower them (and choose the band) according to C, Nd, S and the user's
    optimisation level.
    """

    work_id: Id
    task_id: Id
    scene: BlobRef
    image_width: Extent
    image_height: Extent
    rect: Rectangle
    complexity: Unit
    neighbour_difference: Unit = 0.0
    baseline: Baseline
    optimisation: Level
    seed: Seed
    variant: Variant | None = None
    spp: Samples | None = None           # the samples the Master's allocation asks for (rules
                                         # `samples`): at the baseline's depth, no band; None:
                                         # the agent's fuzzy rules choose (rules `paper`)
    sample_weight: Annotated[float, Meta(gt=0, le=1e6)] = 1.0   # K / spp: see render/pixel_kernel
    sample_map: SampleMap | None = None  # rules `samples`: samples per block, their mean `spp`
                                         # (None: `spp` for every pixel; old clients)
    pass_index: Annotated[int, Meta(ge=0, le=1 << 16)] = 0   # 0: the task's first pass; k > 0:
                                         # another pass over the same rect and map, own seed

    def __post_init__(self) -> None:
        _check_fits(self.rect, self.image_width, self.image_height, f"task {self.task_id}")
        _check_map(self.sample_map, self.rect, f"task {self.task_id}")

    @property
    def row_id(self) -> str:
        return pass_row_id(self.task_id, self.pass_index)


class TileResult(_Value, tag="tile-result", kw_only=True):
    """A rendered task (inform): its exact sample sums over `region`, stored as a blob (float32
    `.npy`, (region.height, region.width, 8): filter-weighted R, G, B and weight of all samples,
    then of the odd samples alone).
    `region` is `spec.tile` grown by the film filter's reach (None: `spec.tile` itself): the
    Master adds the sums."""

    work_id: Id
    task_id: Id
    spec: TileSpec
    tile: BlobRef
    region: Rectangle | None = None
    t_real: Seconds
    t_est: Seconds | None = None
    rl: Level | None = None              # the labels the agent's rules chose
    ls: Level | None = None
    ibs: Level | None = None
    nonfinite_pixels: Annotated[int, Meta(ge=0)] = 0
    left_out: Annotated[tuple[Text, ...], Meta(max_length=8)] = ()  # e.g. "band 3 -> 0: ..."
    kernels: Kernels = 0                 # kernels compiled for this task (0: all reused)
    pass_index: Annotated[int, Meta(ge=0, le=1 << 16)] = 0   # the render-task's pass
    # The pass's splat weight per unit area over its rectangle and the samples it rendered
    # (render/pixel_kernel): the Master scales passes by them (agents/master_composition).
    # None: sums added as they are (a splatting integrator's whole-image share; old agents).
    density: Annotated[float, Meta(gt=0, le=1e12)] | None = None
    samples: Annotated[int, Meta(ge=0, le=1 << 52)] = 0

    @property
    def sums_region(self) -> Rectangle:
        return self.region or self.spec.tile

    @property
    def row_id(self) -> str:
        return pass_row_id(self.task_id, self.pass_index)


def pass_row_id(task_id: str, pass_index: int) -> str:
    """The id of a task's pass where passes are kept one per row (the Blackboard, the Master's
    progress): the task's own id for its first pass, `TASK:pK` for the top-up pass k."""
    return task_id if pass_index == 0 else f"{task_id}:p{pass_index}"


def split_row_id(row_id: str) -> tuple[str, int]:
    """(task id, pass index) of a `pass_row_id`."""
    task_id, sep, k = row_id.rpartition(":p")
    if sep and task_id and k.isdigit():
        return task_id, int(k)
    return row_id, 0


class FailureKind(StrEnum):
    SCENE_UNAVAILABLE = "scene-unavailable"   # the Repository did not deliver it
    DIGEST_MISMATCH = "digest-mismatch"       # what was fetched is not what was named
    RENDER_ERROR = "render-error"             # Mitsuba raised
    NONFINITE_PIXELS = "nonfinite-pixels"     # NaN or Inf in the tile
    STORE_FAILED = "store-failed"             # the tile could not be stored
    CANCELLED = "cancelled"
    INTERNAL_ERROR = "internal-error"


class TaskFailed(_Value, tag="task-failed", kw_only=True):
    """A task the agent could not finish (failure), with what it takes to reproduce it."""

    work_id: Id
    task_id: Id
    spec: TileSpec
    kind: FailureKind
    detail: Text = ""


class WorkResult(_Value, tag="work-result", kw_only=True):
    """The finished work (inform to the user)."""

    work_id: Id
    image_exr: BlobRef
    image_png: BlobRef
    report: BlobRef
    seconds: Seconds


class WorkFailed(_Value, tag="work-failed", kw_only=True):
    """A work given up (failure to the user): why, and the failures that decided it."""

    work_id: Id
    reason: Text
    task_id: Id | None = None
    failures: Annotated[tuple[TaskFailed, ...], Meta(max_length=16)] = ()


class RepositoryQuery(_Value, tag="repository-query", kw_only=True):
    """Where is the Model Repository's HTTP server? (query-ref)"""


class RepositoryInfo(_Value, tag="repository-info", kw_only=True):
    """The answer: PUT /blobs/<sha256> or POST /blobs under `base_url`, GET /blobs/<sha256>."""

    base_url: Url
    max_blob_bytes: Bytes


Content = (WorkRequest | PrepareScene | WorkAnnouncement | ProfileReport | AnalyseScene | Analysis
           | ChooseRoulette | Roulette | CallForBids | Bid | RenderTask
           | TileResult | TaskFailed | WorkResult | WorkFailed | RepositoryQuery | RepositoryInfo)

RENDERING = register_ontology(Ontology(
    ONTOLOGY_NAME, WorkRequest, PrepareScene, WorkAnnouncement, ProfileReport, TaskCost, AnalyseScene, Analysis,
    CallForBids, Bid, RenderTask,
    TileResult, TaskFailed, WorkResult, WorkFailed, RepositoryQuery, RepositoryInfo,
    BlobRef, Rectangle, TileSpec, TaskOutline, OpenTask, BidChoice, Requirement, Capabilities,
    Baseline, ChooseRoulette, Roulette, RouletteCandidate))


def check(term):
    """`term` itself if it satisfies every range of the schema; ContentError naming the field
    otherwise (msgspec checks ranges only when decoding)."""
    RENDERING.decode(RENDERING.encode(term))
    return term
