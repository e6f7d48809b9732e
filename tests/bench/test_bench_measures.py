"""The pure parts of the benchmark: curve interpolation, baseline tile shapes, trace overheads."""

import json

import numpy as np
import pytest

from farm_runs import trace_overheads
from plain_curve import CurvePoint, error_at_time, time_at_error
from tile_costs import CostMap, equal_strips, equal_tiles

from magarro.ontology.rectangle import Rectangle


def point(spp, seconds, relmse):
    return CurvePoint(spp=spp, seconds=seconds, relmse=relmse, flip=relmse, seconds_all=(seconds,))


CURVE = [point(4, 1.0, 0.16), point(16, 4.0, 0.04), point(64, 16.0, 0.01)]


def test_error_at_time__between_points__loglog_interpolation():
    # error ~ 1/time here: at 2 s, 0.08
    assert error_at_time(CURVE, 2.0) == pytest.approx(0.08)
    assert error_at_time(CURVE, 4.0) == pytest.approx(0.04)


def test_error_at_time__outside_measured_range__none():
    assert error_at_time(CURVE, 0.5) is None
    assert error_at_time(CURVE, 100.0) is None
    assert error_at_time(CURVE, float("nan")) is None


def test_time_at_error__inverse_of_error_at_time():
    assert time_at_error(CURVE, 0.02) == pytest.approx(8.0)
    assert error_at_time(CURVE, time_at_error(CURVE, 0.05)) == pytest.approx(0.05)


def test_time_at_error__noisy_non_monotone_point__skipped():
    noisy = CURVE + [point(32, 8.0, 0.05)]       # worse than the 4 s point: not on the curve
    assert time_at_error(noisy, 0.02) == pytest.approx(8.0)


@pytest.mark.parametrize("width,height,size", [(160, 120, 32), (64, 48, 16), (7, 5, 3), (1, 1, 8)])
def test_equal_tiles__cover_image_exactly_once(width, height, size):
    cover = np.zeros((height, width), int)
    for r in equal_tiles(width, height, size):
        cover[r.y:r.y1, r.x:r.x1] += 1
    assert (cover == 1).all()


@pytest.mark.parametrize("n", [1, 2, 3, 8, 120])
def test_equal_strips__n_strips_cover_image(n):
    strips = equal_strips(160, 120, n)
    assert len(strips) == n
    assert sum(r.size for r in strips) == 160 * 120
    assert max(r.height for r in strips) - min(r.height for r in strips) <= 1


def test_equal_strips__more_strips_than_rows__value_error():
    with pytest.raises(ValueError):
        equal_strips(10, 4, 5)


def test_cost_map__rect_cost_is_fixed_plus_density_over_grown_rect():
    m = CostMap(density=np.full((10, 10), 0.01), fixed=0.004, margin=1, block=5)
    assert m.seconds(Rectangle(2, 2, 3, 3)) == pytest.approx(0.004 + 25 * 0.01)
    assert m.seconds(Rectangle(0, 0, 10, 10)) == pytest.approx(0.004 + 1.0)   # clipped at the image


def rec(t, event, agent, perf, content, protocol="fipa-contract-net"):
    return {"t": t, "event": event, "agent": agent, "performative": perf, "protocol": protocol,
            "content": json.dumps(content, separators=(",", ":"))}


def test_trace_overheads__two_tasks_one_agent__gaps_and_extra():
    # cfp at 0; accept task 0 at 0.1, result at 1.2 (T_real 1.0); accept task 1 at 1.3, result at 2.5 (T_real 1.0)
    w = {"work-id": "w1"}
    records = [rec(0.0, "send", "m", "cfp", w),
               rec(0.1, "recv", "r", "accept-proposal", {**w, "task-id": "0"}),
               rec(1.2, "send", "r", "inform", {**w, "task-id": "0"}),
               rec(1.3, "recv", "r", "accept-proposal", {**w, "task-id": "1"}),
               rec(2.5, "send", "r", "inform", {**w, "task-id": "1"}),
               rec(2.6, "send", "x", "inform", {"work-id": "other", "task-id": "9"})]
    report = {"work_id": "w1", "per_task": [{"task": "0", "t_real": 1.0}, {"task": "1", "t_real": 1.0}]}
    o = trace_overheads(records, report)
    assert o["auction_gap_s"]["n"] == 2
    assert o["auction_gap_total_s"] == pytest.approx(0.2)
    assert o["agent_extra_total_s"] == pytest.approx(0.3)
    assert o["messages"] == 4             # every send in the slice, the other work's included
    assert o["messages_per_task"] == pytest.approx(2.0)


def test_power_fit__exact_power_law__recovered():
    from report_tables import power_fit

    curve = [{"seconds": t, "relmse": 0.5 * t ** -1.0} for t in (0.1, 1.0, 10.0)]
    c, k = power_fit(curve)
    assert c == pytest.approx(0.5)
    assert k == pytest.approx(-1.0)


def test_rendered_area__bands_grow_tiles_clipped_at_the_image():
    from paper_tables import rendered_area

    # two 5x10 halves of a 10x10 image, band 1: each grows to 6x10 (clipped at the outer edges)
    row = {"per_task": [{"rect": [0, 0, 5, 10], "band": 1}, {"rect": [5, 0, 5, 10], "band": 1}]}
    assert rendered_area(row, 10, 10) == pytest.approx(1.2)


def test_overhead_breakdown__shares_of_wall_and_rendering_work():
    from report_tables import overhead_breakdown

    row = {"agents": 2, "config": "L3-N", "master_seconds": 10.0, "farm_startup_s": 1.0,
           "phases": {"analysis": 1.0, "profiling": 1.0, "rendering": 7.5, "composition": 0.5},
           "per_task": [{"t_real": 7.0}, {"t_real": 7.0}],
           "trace": {"auction_gap_total_s": 0.4, "agent_extra_total_s": 0.2, "messages": 30,
                     "messages_per_task": 15.0, "by_protocol": {}}}
    o = overhead_breakdown(row)
    assert o["rendering_work_per_agent"] == pytest.approx(7.0)
    assert o["overhead_share"] == pytest.approx(0.3)
    assert o["seconds"]["auction and messages (per agent)"] == pytest.approx(0.2)
    assert o["seconds"]["idle at the end (imbalance)"] == pytest.approx(7.5 - 7.0 - 0.2 - 0.1)


def test_trace_overheads__top_up_pass__matched_to_its_own_row():
    # task 0's first pass (T_real 1.0) then its top-up pass 1 (T_real 0.5) on the same agent: the
    # pass's accept and result carry pass-index 1 and are matched with the pass's own T_real
    w = {"work-id": "w1"}
    records = [rec(0.0, "send", "m", "cfp", w),
               rec(0.1, "recv", "r", "accept-proposal", {**w, "task-id": "0"}),
               rec(1.2, "send", "r", "inform", {**w, "task-id": "0"}),
               rec(1.3, "recv", "r", "accept-proposal", {**w, "task-id": "0", "pass-index": 1}),
               rec(1.9, "send", "r", "inform", {**w, "task-id": "0", "pass-index": 1})]
    report = {"work_id": "w1", "per_task": [{"task": "0", "pass": 0, "t_real": 1.0},
                                            {"task": "0", "pass": 1, "t_real": 0.5}]}
    o = trace_overheads(records, report)
    assert o["auction_gap_s"]["n"] == 2
    assert o["auction_gap_total_s"] == pytest.approx(0.2)
    assert o["agent_extra_s"]["n"] == 2
    assert o["agent_extra_total_s"] == pytest.approx(0.1 + 0.1)


def test_row_of__row_id_or_pass_index__same_row():
    from farm_runs import row_of

    assert row_of('{"task-id":"3"}') == "3"
    assert row_of('{"task-id":"3","pass-index":2}') == "3:p2"
    assert row_of('{"task-id":"3:p2"}') == "3:p2"
    assert row_of('{"work-id":"w"}') is None


def test_rendered_area__top_up_passes_cover_no_new_pixels():
    from paper_tables import rendered_area

    row = {"per_task": [{"rect": [0, 0, 10, 10], "band": 0, "pass": 0},
                        {"rect": [0, 0, 10, 10], "band": 0, "pass": 1}]}
    assert rendered_area(row, 10, 10) == pytest.approx(1.0)


def test_spp_mean__tasks_over_their_rects_plus_an_added_pilot():
    from paper_tables import samples_rendered, spp_mean

    tasks = [{"rect": [0, 0, 5, 10], "spp": 10}, {"rect": [5, 0, 5, 10], "spp": 30}]
    assert spp_mean({"per_task": tasks}, 10, 10) == pytest.approx(20.0)
    # rules samples keep the pilot's 4 samples in the image; the paper's rules throw them away
    kept = {"per_task": tasks, "render_path": {"pilot": {"spp": 4, "added": True}, "rendered_samples": 2500}}
    thrown = {"per_task": tasks, "render_path": {"pilot": {"spp": 4, "added": False}}}
    assert spp_mean(kept, 10, 10) == pytest.approx(24.0)
    assert spp_mean(thrown, 10, 10) == pytest.approx(20.0)
    assert samples_rendered(kept, 10, 10) == pytest.approx(25.0)
    assert samples_rendered(thrown, 10, 10) is None


def _cell(seconds, relmse, flip=0.1, spp=100):
    return {"seconds": seconds, "rendering": seconds / 2, "relmse": relmse, "flip": flip, "spp_mean": spp}


def test_equal_time_rows__both_rule_sets__own_rows():
    from report_tables import equal_time_rows

    curve = [CurvePoint(spp=s, seconds=t, seconds_all=(t,), relmse=e, flip=f)
             for s, t, e, f in [(16, 0.1, 0.04, 0.1), (64, 0.4, 0.01, 0.05), (256, 1.6, 0.0025, 0.025)]]
    table = {"2:L3-N": _cell(0.4, 0.02), "2:L3-N-samples": _cell(0.4, 0.008)}
    rows = equal_time_rows(table, curve, error_at_time, time_at_error)
    assert [(r["rules"], r["opt"]) for r in rows] == [("paper", "N"), ("samples", "N")]
    assert rows[0]["plain_relmse_at_seconds"] == pytest.approx(0.01)
    assert rows[1]["relmse"] == 0.008
    assert equal_time_rows(table, curve, error_at_time, time_at_error, ("samples",))[0]["rules"] == "samples"


def test_before_after_lines__old_run_beside_both_rule_sets():
    from report_tables import before_after_lines, before_cells

    old = {"date": "then", "scene": {"spp": 256}, "cells": {"2:L3-N": _cell(1.68, 0.0139, spp=75)},
           "plain_curve": [{"spp": 256, "seconds": 1.75, "relmse": 0.0018, "flip": 0.0279}]}
    results = {"before": before_cells(old), "scene": {"spp": 256},
               "cells": {"2:L3-N": _cell(1.2, 0.0130, spp=80), "2:L3-N-samples": _cell(1.1, 0.0030, spp=170)},
               "plain_curve": [{"spp": 256, "seconds": 1.5, "relmse": 0.0017, "flip": 0.027}]}
    lines = before_after_lines(results)
    row = next(line for line in lines if line.startswith("L3-N "))
    assert "1.68 / 0.0139" in row and "1.20 / 0.0130" in row and "1.10 / 0.0030" in row
    assert "before 1.75" in lines[-1] and "now 1.50" in lines[-1]
    assert before_after_lines({"cells": {}}) == []


def test_cost_map__unknown_render_path__value_error():
    from tile_costs import measure_cost_map, measure_tiles

    with pytest.raises(ValueError, match="render path"):
        measure_cost_map(None, spp=4, max_depth=4, path="tiles")
    with pytest.raises(ValueError, match="render path"):
        measure_tiles(None, [], spp=4, max_depth=4, path="tiles")


def test_cost_map__kernel_path_on_a_real_scene__positive_density_no_margin():
    # measure_cost_map's set-up: one drjit thread (on two, under load, a call of the same
    # render read 2 or 22 ms, one worker waiting on the other). And samples enough that a
    # block's own work dwarfs a call's fixed cost: at 4 spp a 16x16 image's 8x8 block is 256
    # samples, 0.05 ms against a fixed 1.8-2.3 ms and its jitter, so all four blocks could
    # read less than the fixed cost (density 0 everywhere); at 1024 spp a block's samples took
    # 29-35 ms (density > 0 unless the fixed cost's median of 5 is itself 15x too long)
    import drjit as dr
    from tile_costs import measure_cost_map, measure_tiles

    from magarro.render.scene import load_scene
    from magarro.scenes import Baseline

    scene = load_scene("cornell", width=16, height=16, baseline=Baseline(spp=4, max_depth=3))
    before = dr.thread_count()
    dr.set_thread_count(1)
    try:
        m = measure_cost_map(scene, spp=1024, max_depth=3, block=8)
        [seconds] = measure_tiles(scene, [Rectangle(0, 0, 8, 8)], spp=1024, max_depth=3)
    finally:
        dr.set_thread_count(before)
    assert m.margin == 0 and m.density.shape == (16, 16) and m.fixed > 0
    assert (m.density >= 0).all() and m.total() > 0
    for y in (0, 8):       # one value per block: its seconds less the fixed cost, per pixel
        for x in (0, 8):
            assert (m.density[y:y + 8, x:x + 8] == m.density[y, x]).all()
    assert seconds > m.fixed      # a block's 65536 samples cost more than a call's fixed part


def test_process_cpu_seconds__own_process_busy__counts_its_cpu_time():
    import os
    import time

    from farm_runs import process_cpu_seconds

    before = process_cpu_seconds(os.getpid())
    end = time.process_time() + 0.2
    while time.process_time() < end:
        pass
    after = process_cpu_seconds(os.getpid())
    # clock ticks of 10 ms: 0.2 s of spinning reads 0.17-0.3 s
    assert 0.15 < after - before < 0.5


def test_equal_time_rows__cpu_seconds__plain_curve_on_cpu_time():
    from report_tables import equal_time_rows

    # plain uses 2 CPU seconds per wall second; the farm's work took 0.4 s wall and 1.6 CPU s
    curve = [CurvePoint(spp=s, seconds=t, seconds_all=(t,), relmse=e, flip=0.1, cpu_seconds=2 * t)
             for s, t, e in [(16, 0.1, 0.04), (64, 0.4, 0.01), (256, 1.6, 0.0025)]]
    table = {"2:L3-N-samples": {**_cell(0.4, 0.008), "cpu_seconds": 1.6}}
    [row] = equal_time_rows(table, curve, error_at_time, time_at_error, ("samples",))
    assert row["plain_relmse_at_seconds"] == pytest.approx(0.01)
    assert row["plain_relmse_at_cpu"] == pytest.approx(0.005)   # plain's 0.8 s wall = 1.6 CPU s
    old = [CurvePoint(spp=p.spp, seconds=p.seconds, seconds_all=p.seconds_all, relmse=p.relmse,
                      flip=p.flip) for p in curve]
    assert equal_time_rows(table, old, error_at_time, time_at_error, ("samples",))[0]["plain_relmse_at_cpu"] is None
