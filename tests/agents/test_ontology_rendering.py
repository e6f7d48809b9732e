"""The magarro-rendering and magarro-blackboard ontologies: round trips, strict decoding, bounds."""

import hashlib

import msgspec
import pytest

from magarro.ontology.blackboard import (
    BLACKBOARD, BbAssign, BbCreateWork, BbError, BbErrorReason, BbQuery, BbRelease, BbRow, BbRows,
    BbTask, BbWriteEstimate, BbWriteReal, Order, TaskState,
)
from magarro.ontology.language import ContentError, ontology_named
from magarro.ontology.rendering import (
    MAX_TASKS, RENDERING, Bid, BidChoice, BlobRef, CallForBids,
    FailureKind, Level, OpenTask, PrepareScene, ProfileReport, Rectangle, RenderTask,
    RepositoryInfo, RepositoryQuery, Rules, TaskCost,
    TaskFailed, TaskOutline, TileResult, TileSpec, WorkAnnouncement, WorkFailed, WorkRequest,
    WorkResult, check,
)
from magarro.platform.acl import MAX_CONTENT_BYTES
from magarro.ontology.baseline import Baseline

SHA = hashlib.sha256(b"scene").hexdigest()
REF = BlobRef(url=f"http://127.0.0.1:41234/blobs/{SHA}", sha256=SHA, size=5)
RECT = Rectangle(x=16, y=0, width=16, height=8)
SPEC = TileSpec(scene_sha256=SHA, image_width=64, image_height=32, rect=RECT, band=4, spp=16,
                max_depth=8, seed=7, variant="llvm_ad_rgb")
RESULT = TileResult(work_id="w1", task_id="t1", spec=SPEC, tile=REF, t_real=0.25, t_est=0.2,
                    rl=Level.S, ls=Level.N, ibs=Level.VS)
FAILED = TaskFailed(work_id="w1", task_id="t1", spec=SPEC, kind=FailureKind.RENDER_ERROR,
                    detail="drjit: out of memory")

RENDERING_TERMS = [
    WorkRequest(work_id="w1", scene=REF, scene_name="cornell", level=3, optimisation=Level.N,
                reference=REF),
    WorkAnnouncement(work_id="w1", scene=REF, image_width=64, image_height=32,
                     baseline=Baseline(spp=64, max_depth=8), optimisation=Level.VB,
                     tasks=(TaskOutline(task_id="t1", rect=RECT, complexity=0.5,
                                        neighbour_difference=0.1),)),
    CallForBids(work_id="w1", tasks=(OpenTask(task_id="t1", complexity=0.9, t_est=1.5),
                                     OpenTask(task_id="t2", complexity=0.1))),
    Bid(work_id="w1", choices=(BidChoice(task_id="t1", t_est=1.2), BidChoice(task_id="t2"))),
    RenderTask(work_id="w1", task_id="t1", scene=REF, image_width=64, image_height=32, rect=RECT,
               complexity=0.5, baseline=Baseline(spp=64, max_depth=8), optimisation=Level.N,
               seed=2**32 - 1, variant="scalar_rgb"),
    RESULT,
    FAILED,
    WorkResult(work_id="w1", image_exr=REF, image_png=REF, report=REF, seconds=12.5),
    WorkFailed(work_id="w1", reason="task t1 failed on 3 different agents", task_id="t1",
               failures=(FAILED,)),
    RepositoryQuery(),
    RepositoryInfo(base_url="http://127.0.0.1:41234", max_blob_bytes=1 << 30),
    # the render path's terms and fields: rule set and budgets, prepare-scene, the pilot's sums,
    # allocated samples, sums over a region
    WorkRequest(work_id="w2", scene=REF, rules=Rules.PAPER, time_budget=60.0, target_error=0.002),
    PrepareScene(work_id="w1", scene=REF, max_depth=8),
    ProfileReport(work_id="w1", costs=(TaskCost(task_id="t1", cost=2.0, profile_seconds=0.04,
                                                 profile_spp=5),), pilot=REF, pilot_region=RECT,
                  pilot_spp=5, kernels=1),
    RenderTask(work_id="w1", task_id="t1", scene=REF, image_width=64, image_height=32, rect=RECT,
               complexity=0.5, baseline=Baseline(spp=64, max_depth=8), optimisation=Level.N,
               seed=3, spp=300),
    TileResult(work_id="w1", task_id="t1", spec=SPEC, tile=REF, t_real=0.5,
               region=Rectangle(x=9, y=0, width=30, height=15), kernels=0),
]

BLACKBOARD_TERMS = [
    BbQuery(id_work="w1", state=TaskState.OPEN, order=Order.COMPLEXITY_DESC, limit=8),
    BbRows(rows=(BbRow(id_work="w1", id_task="t1", size=128, complexity=0.5, t_est=1.0,
                       t_real=1.1, agent="render-1@localhost", state=TaskState.DONE, attempts=1,
                       result=RESULT),), total=1),
    BbCreateWork(id_work="w1", tasks=(BbTask(id_task="t1", size=128, complexity=0.5),)),
    BbWriteEstimate(id_work="w1", id_task="t1", t_est=0.5),
    BbAssign(id_work="w1", id_task="t1", agent="render-1@localhost"),
    BbWriteReal(id_work="w1", id_task="t1", t_real=0.6, result=RESULT),
    BbRelease(id_work="w1", id_task="t1", reason="timed out", give_up=True),
    BbError(reason=BbErrorReason.UNAUTHORISED, detail="t1 is assigned to render-2"),
]


@pytest.mark.parametrize("term", RENDERING_TERMS, ids=lambda t: type(t).__name__)
def test_rendering__each_term__round_trips(term):
    text = RENDERING.encode(term)
    assert RENDERING.decode(text) == term
    assert ontology_named("magarro-rendering") is RENDERING


@pytest.mark.parametrize("term", BLACKBOARD_TERMS, ids=lambda t: type(t).__name__)
def test_blackboard__each_term__round_trips(term):
    assert BLACKBOARD.decode(BLACKBOARD.encode(term)) == term
    assert ontology_named("magarro-blackboard") is BLACKBOARD


def test_terms__tags_and_fields__kebab_case_on_the_wire():
    assert RENDERING.encode(RepositoryInfo(base_url="http://h:1", max_blob_bytes=2)) == \
        '{"@type":"repository-info","base-url":"http://h:1","max-blob-bytes":2}'
    assert set(RENDERING.tags) >= {"render-task", "work-request", "tile-result", "bid",
                                   "blob-ref", "task-failed"}
    assert set(BLACKBOARD.tags) >= {"bb-query", "bb-rows", "bb-write-estimate", "bb-write-real"}


@pytest.mark.parametrize("term", RENDERING_TERMS + BLACKBOARD_TERMS, ids=lambda t: type(t).__name__)
def test_terms__frozen_and_keyword_only(term):
    assert type(term).__struct_config__.frozen
    if term.__struct_fields__:
        with pytest.raises(AttributeError):
            setattr(term, term.__struct_fields__[0], None)
        with pytest.raises(TypeError):
            type(term)(*[getattr(term, f) for f in term.__struct_fields__])


def _mangle(term, **changes):
    raw = msgspec.json.decode(RENDERING.encode(term))
    raw.update(changes)
    return msgspec.json.encode(raw)


@pytest.mark.parametrize("text, match", [
    (_mangle(REF, sha256="abc"), r"sha256"),                       # not a digest
    (_mangle(REF, sha256=SHA.upper()), r"sha256"),                 # digests are lower-case hex
    (_mangle(REF, url="file:///etc/passwd"), r"url"),              # HTTP only
    (_mangle(REF, size=-1), r"size"),
    (_mangle(REF, extra=1), r"extra"),                             # unknown field
    (_mangle(RESULT, **{"t-real": 0}), r"t-real"),                 # times are positive
    (_mangle(RESULT, **{"t-real": None}), r"t-real"),              # NaN encodes as null
    (_mangle(SPEC, seed=2**32), r"seed"),
    (_mangle(SPEC, spp=0), r"spp"),
    (_mangle(SPEC, variant="gpu"), r"variant"),
    (_mangle(SPEC, rect={"@type": "rectangle", "x": 60, "y": 0, "width": 16, "height": 8}),
     r"outside the 64x32 image"),
    (_mangle(RESULT, **{"work-id": "../etc"}), r"work-id"),        # ids are plain names
    (b'{"@type":"render-tusk"}', r"unknown type"),
    (b"[1,2]", r"magarro-rendering"),
])
def test_rendering__bad_content__content_error_naming_the_problem(text, match):
    with pytest.raises(ContentError, match=match):
        RENDERING.decode(text)


def test_check__nan_time_built_in_python__content_error():
    with pytest.raises(ContentError, match="t-real"):
        check(TileResult(work_id="w1", task_id="t1", spec=SPEC, tile=REF, t_real=float("nan")))
    assert check(RESULT) is RESULT


def test_tile_spec__band__grows_rectangle_clipped_to_image():
    assert SPEC.tile == Rectangle(x=12, y=0, width=24, height=12)
    corner = Rectangle(x=0, y=0, width=4, height=4).grown(10, 64, 32)
    assert corner == Rectangle(x=0, y=0, width=14, height=14)
    assert "seed 7" in SPEC.describe() and SHA[:12] in SPEC.describe()


def test_rectangle__size__is_width_times_height():
    assert RECT.size == 128


def test_announcement__max_tasks_worst_case__fits_acl_content_limit():
    tasks = tuple(TaskOutline(task_id=f"task-{i:05d}", rect=Rectangle(
        x=10000, y=10000, width=1000, height=1000), complexity=0.123456789012345,
        neighbour_difference=0.98765432109876) for i in range(MAX_TASKS))
    work = WorkAnnouncement(work_id="w" * 40, scene=REF, image_width=20000, image_height=20000,
                            baseline=Baseline(spp=1024, max_depth=8), optimisation=Level.N,
                            tasks=tasks)
    assert len(RENDERING.encode(work).encode()) < MAX_CONTENT_BYTES
    too_many = _mangle(work, tasks=[msgspec.to_builtins(tasks[0])] * (MAX_TASKS + 1))
    with pytest.raises(ContentError, match="tasks"):
        RENDERING.decode(too_many)


def test_blackboard__bad_query__content_error():
    with pytest.raises(ContentError, match="order"):
        BLACKBOARD.decode(b'{"@type":"bb-query","id-work":"w1","order":"random"}')
    with pytest.raises(ContentError, match="id-work"):
        BLACKBOARD.decode(b'{"@type":"bb-query"}')


def test_work_request__nonpositive_time_or_target__content_error():
    for field in ("time-budget", "target-error"):
        raw = RENDERING.encode(WorkRequest(work_id="w1", scene=REF)).replace(
            '"work-id"', f'"{field}":0,"work-id"')
        with pytest.raises(ContentError, match=field.split("-")[0]):
            RENDERING.decode(raw)


def test_tile_result__no_region__sums_cover_the_spec_tile():
    assert RESULT.sums_region == SPEC.tile
