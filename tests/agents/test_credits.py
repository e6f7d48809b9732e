"""The credit ledger: rewards near the estimate, penalties for failures and timeouts, exclusion."""

import math

import pytest

from magarro.agents.credits import (
    BID_THRESHOLD, CREDIT_MAX, CREDIT_MIN, FAILURE_PENALTY, INITIAL_CREDIT, MAX_CONSECUTIVE_FAILURES,
    REWARD, TIMEOUT_PENALTY, CreditError, CreditLedger, TaskOutcome, apply, apply_all,
)

OK = TaskOutcome.finished


def test_ledger__unknown_agent__initial_credit_and_may_bid():
    ledger = CreditLedger()
    assert ledger.credit("a") == INITIAL_CREDIT and ledger.may_bid("a")


@pytest.mark.parametrize("t_est, t_real, earned", [
    (10.0, 10.0, REWARD),          # exact estimate: full reward
    (10.0, 20.0, REWARD / 2),      # 2x too slow
    (20.0, 10.0, REWARD / 2),      # 2x too fast: same as too slow
    (1.0, 100.0, REWARD / 100),    # 100x off: almost nothing, still positive
])
def test_finished__estimate_accuracy__scales_reward(t_est, t_real, earned):
    ledger = apply(CreditLedger(), OK("a", t_est=t_est, t_real=t_real))
    assert ledger.credit("a") == pytest.approx(INITIAL_CREDIT + earned)
    assert ledger.record("a").finished == 1


@pytest.mark.parametrize("outcome, penalty", [
    (TaskOutcome.failed("a"), FAILURE_PENALTY),
    (TaskOutcome.timed_out("a"), TIMEOUT_PENALTY),
    (TaskOutcome.vanished("a"), TIMEOUT_PENALTY),
])
def test_failure_kinds__penalised__timeouts_more_than_failures(outcome, penalty):
    assert apply(CreditLedger(), outcome).credit("a") == INITIAL_CREDIT - penalty
    assert TIMEOUT_PENALTY > FAILURE_PENALTY


def test_apply__old_ledger__unchanged():
    empty = CreditLedger()
    apply(empty, TaskOutcome.failed("a"))
    assert empty.credit("a") == INITIAL_CREDIT and dict(empty.records) == {}


def test_consecutive_failures__from_best_credit__agent_loses_its_bids():
    ledger = apply_all(CreditLedger(), [OK("a", t_est=1, t_real=1)] * 50)
    assert ledger.credit("a") == CREDIT_MAX
    for _ in range(MAX_CONSECUTIVE_FAILURES - 1):
        ledger = apply(ledger, TaskOutcome.failed("a"))
        assert ledger.may_bid("a")
    ledger = apply(ledger, TaskOutcome.failed("a"))
    assert not ledger.may_bid("a")


def test_failures_between_successes__credit_sinks__below_threshold_loses_bids():
    ledger = CreditLedger()
    for _ in range(20):
        if not ledger.may_bid("a"):
            break
        ledger = apply_all(ledger, [TaskOutcome.failed("a"), OK("a", t_est=1, t_real=1)])
    assert not ledger.may_bid("a") and ledger.credit("a") <= BID_THRESHOLD
    assert ledger.record("a").consecutive_failures < MAX_CONSECUTIVE_FAILURES


def test_success__after_failures__resets_consecutive_count():
    ledger = apply_all(CreditLedger(), [TaskOutcome.failed("a"), TaskOutcome.failed("a"),
                                        OK("a", t_est=1, t_real=1)])
    assert ledger.record("a").consecutive_failures == 0 and ledger.may_bid("a")


def test_credit__many_outcomes__clamped():
    assert apply_all(CreditLedger(), [TaskOutcome.timed_out("a")] * 40).credit("a") == CREDIT_MIN
    assert apply_all(CreditLedger(), [OK("a", t_est=1, t_real=1)] * 40).credit("a") == CREDIT_MAX


def test_agents__independent_records():
    ledger = apply_all(CreditLedger(), [TaskOutcome.failed("a"), OK("b", t_est=2, t_real=2)])
    assert ledger.credit("a") < ledger.credit("b")


@pytest.mark.parametrize("t_est, t_real", [(0, 1), (1, 0), (-1, 1), (math.nan, 1), (1, math.inf),
                                           (None, 1), (1, None), (True, 1)])
def test_finished__bad_times__clear_error(t_est, t_real):
    with pytest.raises(CreditError, match="positive finite"):
        TaskOutcome(agent="a", outcome="finished", t_est=t_est, t_real=t_real)


def test_outcome__no_agent_or_unknown_kind__clear_error():
    with pytest.raises(CreditError, match="agent"):
        TaskOutcome.failed("")
    with pytest.raises(ValueError, match="exploded"):
        TaskOutcome(agent="a", outcome="exploded")
