"""The time budget's parts, pure (no SPADE): top-up passes (agents/top_up) and their rows on
the Blackboard, the whole-image pilot's bands and
costs (agents/pilot_plan), the image encoded in memory, the work timeline's attribution."""

import numpy as np
import pytest

from magarro.agents.top_up import (
    MIN_PASS_S, PASS_FIXED_S, TASK_SPEED_PRIOR_S, choose_top_up, gain_per_second,
    measured_figures,
)
from magarro.agents.work_timeline import WorkTimeline
from magarro.ontology.rendering import (
    BlobRef, Rectangle, TileResult, TileSpec, pass_row_id, split_row_id,
)
from magarro.rules.sample_allocation import TaskFigures

SHA = "0" * 64
W, H = 8, 4


def _figures(**variance):
    return {t: TaskFigures(task_id=t, pixels=1000, variance=v, cost=1e-6, done_spp=4)
            for t, v in variance.items()}


def test_choose_top_up__noisier_task_fewer_samples__chosen_first():
    figures = _figures(a=1.0, b=4.0)
    choice = choose_top_up(figures, {"a": 64, "b": 64}, seconds_left=10.0, speed=1.0,
                           baseline_spp=256)
    assert choice.task_id == "b"
    # gain per second v / (n^2 c): the same noisy task with 4x the samples is worth less
    assert gain_per_second(figures["b"], 256) < gain_per_second(figures["a"], 64)


def test_choose_top_up__pass_sized_to_the_next_best_task_not_beyond():
    figures = _figures(a=1.0, b=4.0)
    choice = choose_top_up(figures, {"a": 64, "b": 64}, seconds_left=1000.0, speed=1.0,
                           baseline_spp=4096)
    # b's gain falls to a's at n = 64 * sqrt(4) = 128: 64 more samples, unless that is shorter
    # than a pass worth its fixed cost (MIN_PASS_S)
    assert choice.spp == max(64, int(MIN_PASS_S / (1000 * 1e-6)))
    assert choice.seconds == pytest.approx(choice.spp * 1000 * 1e-6)


def test_choose_top_up__deadline_close__pass_ends_by_it_or_none():
    figures = _figures(a=1.0)
    choice = choose_top_up(figures, {"a": 64}, seconds_left=0.8, speed=2.0, baseline_spp=256)
    # the pass and its fixed cost end by the deadline
    assert choice.seconds + PASS_FIXED_S <= 0.8 + 1e-9
    assert choice.spp == int((0.8 - PASS_FIXED_S) / (1000 * 1e-6 * 2.0))
    # less than LAST_PASS_MIN_S left: a pass would be mostly its fixed cost
    assert choose_top_up(figures, {"a": 64}, seconds_left=0.45, speed=1.0,
                         baseline_spp=256) is None


def test_choose_top_up__every_task_at_the_cap__none():
    figures = _figures(a=1.0)
    assert choose_top_up(figures, {"a": 16 * 256}, seconds_left=100.0, speed=1.0,
                         baseline_spp=256) is None
    with pytest.raises(ValueError, match="speed"):
        choose_top_up(figures, {"a": 4}, seconds_left=1.0, speed=0.0, baseline_spp=256)


def test_measured_figures__each_task_at_its_own_speed__unmeasured_at_the_works():
    figures = _figures(a=1.0, b=1.0, c=1.0)
    # a's passes took 1.5x their prediction over 6 s, b's 0.8x; c has none finished
    out = measured_figures(figures, {"a": (9.0, 6.0), "b": (4.0, 5.0)}, speed=1.2)
    prior = TASK_SPEED_PRIOR_S
    assert out["a"].cost == pytest.approx(1e-6 * (9.0 + 1.2 * prior) / (6.0 + prior))
    assert out["b"].cost == pytest.approx(1e-6 * (4.0 + 1.2 * prior) / (5.0 + prior))
    assert out["c"].cost == pytest.approx(1e-6 * 1.2)
    assert out["a"].variance == figures["a"].variance and out["a"].pixels == 1000
    # a wild measurement is bounded to 4x the pilot's cost
    assert measured_figures(figures, {"a": (100.0, 1.0)}, speed=1.0)["a"].cost == \
        pytest.approx(4e-6)
    with pytest.raises(ValueError, match="speed"):
        measured_figures(figures, {}, speed=float("nan"))


def test_measured_figures__first_pass_still_rendering__task_waits_for_its_measure():
    figures = _figures(a=1.0, b=1.0, c=1.0)
    # c's first pass renders: no top-up for it yet; a's second pass renders, its first measured
    out = measured_figures(figures, {"a": (3.0, 2.0)}, speed=1.0, rendering={"a", "c"})
    assert set(out) == {"a", "b"}
    assert choose_top_up(out, {"a": 64, "b": 64, "c": 4}, seconds_left=5.0, speed=1.0,
                         baseline_spp=256).task_id in {"a", "b"}


def test_choose_top_up__at_measured_costs__the_underestimated_task_loses_its_lead():
    # At the pilot's costs b looks best (same variance, cheaper); its first pass ran at 2x its
    # prediction while a's kept it: at the measured costs a's pass is chosen, and the pass
    # sized at b's true cost would end by the deadline where the mean speed's would not.
    figures = {"a": TaskFigures(task_id="a", pixels=1000, variance=1.0, cost=1.0e-6, done_spp=4),
               "b": TaskFigures(task_id="b", pixels=1000, variance=1.0, cost=0.8e-6, done_spp=4)}
    so_far = {"a": 64, "b": 64}
    naive = choose_top_up(figures, so_far, seconds_left=1.5, speed=1.5, baseline_spp=256)
    assert naive.task_id == "b"
    measured = measured_figures(figures, {"a": (10.0, 10.0), "b": (20.0, 10.0)}, speed=1.5)
    choice = choose_top_up(measured, so_far, seconds_left=1.5, speed=1.0, baseline_spp=256)
    assert choice.task_id == "a" and choice.seconds <= 1.5 + 1e-9
    # the naive pass of b, at b's real cost (2x its pilot's), overruns the 1.5 s left
    assert naive.spp * 1000 * 0.8e-6 * 2.0 > 1.5


def test_pass_row_id__round_trip__first_pass_is_the_task():
    assert pass_row_id("7", 0) == "7" and split_row_id("7") == ("7", 0)
    assert split_row_id(pass_row_id("7", 3)) == ("7", 3)


def _tile(task_id, spp, pass_index=0):
    rect = Rectangle(x=0, y=0, width=W, height=H)
    spec = TileSpec(scene_sha256=SHA, image_width=W, image_height=H, rect=rect, band=0, spp=spp,
                    max_depth=8, seed=1, variant="llvm_ad_rgb")
    ref = BlobRef(url="http://localhost/blobs/" + SHA, sha256=SHA, size=1)
    return TileResult(work_id="w", task_id=task_id, spec=spec, tile=ref, t_real=0.1,
                      region=rect, pass_index=pass_index)


def test_timeline__agent_seconds__attributed_to_pilot_tasks_and_idle():
    timeline = WorkTimeline(started=0.0)
    clock = iter([1.0, 3.0, 3.5, 9.5, 10.0])
    timeline.now = lambda: next(clock)
    timeline.begin("a", "pilot")              # 1.0
    timeline.end("a", "pilot", busy=1.5)      # 3.0: 1.5 rendering, 0.5 other
    timeline.begin("a", "task", label="3")    # 3.5
    timeline.task_done("a", "3", 5.0)         # 9.5: 5 rendering, 1 other
    timeline.rendering_end = 10.0
    kinds = timeline.breakdown()["a"]
    assert kinds == {"prepare": 0.0, "pilot_render": 1.5, "pilot_other": 0.5, "render": 5.0,
                     "task_other": 1.0, "idle": 2.0}


def test_timeline__award_sent_while_the_pilot_continuation_renders__each_second_once():
    # prepare 0-1 (0.8 rendering), continuation 1-2 (0.9), an award at 1.5 whose render (1.0)
    # starts when the continuation ends: its task counts from 2.0, not 1.5, so the kinds add
    # up to the wall time (3.5 s to the rendering's end)
    timeline = WorkTimeline(started=0.0)
    clock = iter([0.0, 1.0, 1.0, 1.5, 2.0, 3.2])
    timeline.now = lambda: next(clock)
    timeline.begin("a", "prepare")
    timeline.end("a", "prepare", label="", busy=0.8)
    timeline.begin("a", "prepare", label="continuation")
    timeline.begin("a", "task", label="0")
    timeline.end("a", "prepare", label="continuation", busy=0.9)
    timeline.task_done("a", "0", 1.0)
    timeline.rendering_end = 3.5
    kinds = timeline.breakdown()["a"]
    assert kinds == pytest.approx({"prepare": 0.3, "pilot_render": 1.7, "pilot_other": 0.0,
                                   "render": 1.0, "task_other": 0.2, "idle": 0.3})
    assert sum(kinds.values()) == pytest.approx(3.5)


def _outline(task_id, x, y, w, h, cost):
    from magarro.ontology.rendering import TaskOutline

    return TaskOutline(task_id=task_id, rect=Rectangle(x=x, y=y, width=w, height=h),
                       complexity=0.5, neighbour_difference=0.0, cost=cost)


def test_pilot_stripes__shares__cover_the_image_once_each_mixing_top_and_bottom():
    from magarro.agents.pilot_plan import STRIPE_ROWS, pilot_stripes

    for parts, height in ((2, 480), (3, 50), (2, 13), (4, 4)):
        cover = np.zeros((height, 40), dtype=int)
        for i in range(parts):
            for r in pilot_stripes(i, parts, 40, height):
                assert r.x == 0 and r.width == 40 and r.height <= STRIPE_ROWS
                cover[r.y:r.y + r.height] += 1
        assert (cover == 1).all(), (parts, height)
    # two agents at 480 rows: 30 stripes each, in both halves of the image
    first, second = pilot_stripes(0, 2, 640, 480), pilot_stripes(1, 2, 640, 480)
    assert len(first) == len(second) == 30
    assert min(r.y for r in second) < 240 < max(r.y for r in first)
    assert pilot_stripes(4, 5, 40, 3) == ()          # fewer rows than agents: nothing to do
    with pytest.raises(ValueError):
        pilot_stripes(3, 3, 40, 10)


def test_continuation_samples__small_share_of_the_baseline__two_else_none():
    # 2 samples (even: the halves stay balanced) while pilot + continuation are within 1/8 of
    # the baseline (256 spp: 5 + 2; 32: 2 + 2); a baseline of 16 gets none; nonsense refused
    from magarro.agents.pilot_plan import continuation_samples, pilot_samples

    assert [continuation_samples(b, pilot_samples(b)) for b in (16, 32, 256, 4096)] == \
        [0, 2, 2, 2]
    assert continuation_samples(64, 7) == 0
    with pytest.raises(ValueError):
        continuation_samples(256, 0)


def test_pilot_costs__each_shares_seconds__split_by_the_maps_cost_over_its_stripes():
    from magarro.agents.pilot_plan import pilot_costs

    # two tasks side by side over the whole height; the right one costs 3x per pixel by the map
    tasks = [_outline("0", 0, 0, 4, 4, cost=16.0), _outline("1", 4, 0, 4, 4, cost=48.0)]
    bands = [((Rectangle(x=0, y=0, width=8, height=1), Rectangle(x=0, y=2, width=8, height=1)),
              2.0),
             ((Rectangle(x=0, y=1, width=8, height=1), Rectangle(x=0, y=3, width=8, height=1)),
              2.0)]
    costs = pilot_costs(tasks, bands, spp=4, baseline_spp=256)
    assert costs["0"].profile_seconds == pytest.approx(1.0)
    assert costs["1"].profile_seconds == pytest.approx(3.0)
    assert costs["1"].cost == pytest.approx(3.0 * 256 / 4) and costs["1"].profile_spp == 4
    # a share that never came (its agent failed): only the covered share is known
    half = pilot_costs(tasks, bands[:1], spp=4, baseline_spp=256)
    assert half["0"].profile_seconds == pytest.approx(0.5)
    assert pilot_costs(tasks, [], spp=4, baseline_spp=256) == {}


def test_blackboard_pass_row__added_assigned_done__and_a_restart_still_matches(tmp_path):
    import msgspec

    from magarro.agents.blackboard_store import BlackboardError, BlackboardStore
    from magarro.ontology.blackboard import BbTask, TaskState

    tasks = (BbTask(id_task="1", size=32, complexity=0.4),)
    store = BlackboardStore(tmp_path / "bb.sqlite")
    store.create_work("w", tasks)
    row = store.add_pass("w", "1", 1)
    assert (row.id_task, row.size, row.state) == ("1:p1", 32, TaskState.OPEN)
    assert store.add_pass("w", "1", 1) == row           # a restarted Master adds it again
    store.assign("w", "1:p1", "agent@localhost")
    tile = msgspec.structs.replace(_tile("1", 8, 1), work_id="w")
    with pytest.raises(BlackboardError, match="1:p1"):   # the first pass's row is not this one
        store.write_real("w", "1", agent="agent@localhost", t_real=1.0, result=tile)
    done = store.write_real("w", "1:p1", agent="agent@localhost", t_real=1.0, result=tile)
    assert done.state is TaskState.DONE and done.result.pass_index == 1
    # the work's tasks are its first passes: creating it again is no conflict
    assert {r.id_task for r in store.create_work("w", tasks)} == {"1", "1:p1"}
    with pytest.raises(BlackboardError):
        store.add_pass("w", "9", 1)                      # no such task
    store.close()


def test_encode_exr__in_memory__read_back_by_mitsuba_bit_exact(tmp_path):
    from magarro.agents.master_composition import encode_exr, encode_png
    from magarro.render.image_io import read_exr

    image = np.random.default_rng(3).exponential(size=(12, 20, 3)).astype(np.float32)
    (tmp_path / "a.exr").write_bytes(encode_exr(image))
    assert np.array_equal(read_exr(tmp_path / "a.exr"), image)
    assert encode_png(image)[:8] == b"\x89PNG\r\n\x1a\n"
    image[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        encode_exr(image)
