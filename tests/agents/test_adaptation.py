"""V_cp adaptation: the log-space update stays positive, finite and converges (the form is argued in
agents/adaptation.py)."""

import math
import random

import pytest

from magarro.agents.adaptation import (
    CLIP, K, AdaptationError, cost_from_profile, estimate_seconds, update_vcp, vcp_from_benchmark,
)


def _run(vcp: float, true_vcp: float, tasks: int, *, noise: float = 0.0, seed: int = 7):
    """Simulate `tasks` tasks of random cost on a machine of power `true_vcp`; return V_cp history."""
    rng = random.Random(seed)
    history = [vcp]
    for _ in range(tasks):
        cost = rng.uniform(0.05, 50.0)
        t_est = estimate_seconds(cost, vcp)
        t_real = cost / true_vcp * math.exp(rng.gauss(0.0, noise))
        vcp = update_vcp(vcp, t_est=t_est, t_real=t_real)
        history.append(vcp)
    return history


def test_update__estimate_exact__vcp_unchanged():
    assert update_vcp(2.5, t_est=3.0, t_real=3.0) == 2.5


def test_update__task_slower_than_estimated__vcp_decreases():
    assert update_vcp(1.0, t_est=1.0, t_real=2.0) < 1.0


def test_update__task_faster_than_estimated__vcp_increases():
    assert update_vcp(1.0, t_est=2.0, t_real=1.0) > 1.0


def test_update__100x_too_slow_and_100x_too_fast__reciprocal_bounded_steps():
    slow = update_vcp(1.0, t_est=1.0, t_real=100.0)
    fast = update_vcp(1.0, t_est=100.0, t_real=1.0)
    assert slow * fast == pytest.approx(1.0)
    assert fast == pytest.approx(math.exp(K * CLIP))  # at most 4**0.1 = 1.149 per task


def test_update__seconds_or_milliseconds__same_result():
    # No unit: only the ratio T_est / T counts (the paper's formula fails this).
    assert update_vcp(1.3, t_est=2.0, t_real=3.0) == pytest.approx(
        update_vcp(1.3, t_est=2000.0, t_real=3000.0))


@pytest.mark.parametrize("factor", [100.0, 1 / 100.0])
def test_update__persistent_100x_error__stays_positive_finite_and_converges(factor):
    history = _run(1.0, factor, 120)
    assert all(math.isfinite(v) and v > 0 for v in history)
    assert history[-1] == pytest.approx(factor, rel=0.01)


@pytest.mark.parametrize("factor", [1e-6, 1e6])
def test_update__10000_tasks_at_extreme_error__clamped_never_overflows(factor):
    vcp = 1.0
    for _ in range(10_000):
        vcp = update_vcp(vcp, t_est=1.0, t_real=factor)
    assert math.isfinite(vcp) and vcp > 0


def test_update__lognormal_noise__converges_to_true_speed():
    history = _run(1.0, 3.0, 400, noise=0.3)
    tail = history[200:]
    log_mean = sum(math.log(v) for v in tail) / len(tail)
    assert math.exp(log_mean) == pytest.approx(3.0, rel=0.05)
    # smoothing: the spread of V_cp is far below the 30% noise of single tasks
    spread = math.sqrt(sum((math.log(v) - log_mean) ** 2 for v in tail) / len(tail))
    assert spread < 0.12


def test_update__one_outlier_in_steady_state__moves_vcp_at_most_15_percent():
    assert update_vcp(2.0, t_est=1.0, t_real=1e4) == pytest.approx(2.0 / 4 ** K)


def test_papers_formula__same_simulation__goes_negative():
    # Documents why the paper's V_cp = (1-k) V_cp + k (T - T_est) is not used.
    vcp, rng, went_negative = 1.0, random.Random(7), False
    for _ in range(50):
        cost = rng.uniform(0.05, 50.0)
        t_est = cost / vcp if vcp > 0 else cost
        t_real = cost / 3.0
        vcp = (1 - K) * vcp + K * (t_real - t_est)
        went_negative |= vcp < 0
    assert went_negative


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf, -math.inf, True, "1.0", None])
@pytest.mark.parametrize("field", ["vcp", "t_est", "t_real"])
def test_update__bad_value__clear_error(field, bad):
    args = {"vcp": 1.0, "t_est": 1.0, "t_real": 1.0, field: bad}
    with pytest.raises(AdaptationError, match={"vcp": "V_cp", "t_est": "T_est",
                                                "t_real": "T_real"}[field]):
        update_vcp(args["vcp"], t_est=args["t_est"], t_real=args["t_real"])


@pytest.mark.parametrize("k", [0.0, 1.5, math.nan])
def test_update__bad_k__clear_error(k):
    with pytest.raises(AdaptationError, match="k"):
        update_vcp(1.0, t_est=1.0, t_real=2.0, k=k)


def test_profile_and_benchmark__round_trip__estimate_matches_profile_scaling():
    vcp = vcp_from_benchmark(seconds=2.0, reference_seconds=4.0)  # twice the reference
    assert vcp == 2.0
    cost = cost_from_profile(0.05, 0.05, vcp)  # 5% of the rays in 50 ms
    assert estimate_seconds(cost, vcp) == pytest.approx(1.0)
    with pytest.raises(AdaptationError, match="fraction"):
        cost_from_profile(0.05, 1.5, vcp)


def test_update__vcp_at_bound__stays_at_bound():
    from magarro.agents.adaptation import VCP_MAX, VCP_MIN
    assert update_vcp(VCP_MAX, t_est=10.0, t_real=1.0) == VCP_MAX
    assert update_vcp(VCP_MIN, t_est=1.0, t_real=10.0) == VCP_MIN
