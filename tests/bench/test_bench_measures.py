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
