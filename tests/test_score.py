"""Protocol 4's bounded score, with known answers: the floor, nested budgets, success rates, bisection."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robust_rl.leaderboard.score import (
    bisect_breaking_budget,
    cascade_order,
    floored,
    grid_brackets,
    nested_worst,
    robustness_radius,
    success_rates,
)


def test_floor_cuts_failures_at_zero_and_leaves_the_rest():
    got = floored([-3.2, -0.0, 0.0, 0.4, 1.7])
    assert got.tolist() == [0.0, 0.0, 0.0, 0.4, 1.7]
    with pytest.raises(ValueError, match="finite"):
        floored([0.1, float("nan")])


def test_floor_removes_how_spectacularly_an_agent_fails():
    """Two agents equal at B <= 1, one crashing far harder at B = 3: the raw AUC ranks it last, the floor ties."""
    a = np.array([[0.9, 0.8], [0.5, 0.4], [-1.0, -2.0]])  # (budgets, seeds)
    b = np.array([[0.9, 0.8], [0.5, 0.4], [-6.0, -7.0]])
    assert a.mean() > b.mean()
    assert floored(a).mean() == floored(b).mean()


def test_nested_worst_carries_the_smaller_budgets_witness():
    budgets = [0.5, 1.0, 2.0]
    tables = [{"random": [10.0, 5.0, 7.0], "mas": [9.0, 6.0, 7.0]},
              {"random": [11.0, 4.0, 8.0], "mas": [12.0, 4.0, 8.0]},   # seed 0: both attacks weaker at 1.0
              {"random": [8.0, 4.5, 7.0], "mas": [3.0, 5.0, 9.0]}]
    worst, witness = nested_worst(budgets, tables)
    assert worst.tolist() == [[9.0, 5.0, 7.0], [9.0, 4.0, 7.0], [3.0, 4.0, 7.0]]
    assert witness[1][0] == {"attack": "mas", "budget": 0.5}    # carried forward: the B = 0.5 δ fits B = 1
    assert witness[1][1] == {"attack": "random", "budget": 1.0}  # new minimum; tie with mas -> listed first
    assert witness[2][2] == {"attack": "random", "budget": 0.5}  # tie at 7.0 keeps the smaller budget
    assert np.all(np.diff(worst, axis=0) <= 0)  # never rises with the budget
    with pytest.raises(ValueError, match="ascending"):
        nested_worst([1.0, 0.5], tables[:2])


def test_a_seed_broken_at_b_stays_broken_at_every_larger_b():
    rng = np.random.default_rng(3)
    budgets = [0.1, 0.2, 0.4, 0.8]
    tables = [{a: rng.normal(0, 100, size=30).tolist() for a in ("random", "mas", "plan")} for _ in budgets]
    worst, _ = nested_worst(budgets, tables)
    broken = worst < 0.0
    for k in range(len(budgets) - 1):
        assert np.all(broken[k + 1][broken[k]])
    assert np.all(np.diff(success_rates(worst, 0.0)) <= 0)


def test_success_rates_known_answer():
    worst = np.array([[5.0, 0.0, -1.0, 3.0], [-5.0, -0.1, -1.0, 3.0]])
    assert success_rates(worst, 0.0).tolist() == [0.75, 0.25]  # a return equal to the threshold survives


def test_grid_brackets():
    budgets = [0.5, 1.0, 2.0]
    worst = np.array([[10.0, -1.0, 10.0], [-1.0, -1.0, 10.0], [-2.0, -3.0, 10.0]])
    assert grid_brackets(budgets, worst, 0.0) == [(0.5, 1.0), (0.0, 0.5), (2.0, math.inf)]
    with pytest.raises(ValueError, match="not nested"):
        grid_brackets(budgets, np.array([[-1.0], [1.0], [-1.0]]), 0.0)


@pytest.mark.parametrize("true_b", [0.37, 1.0, 1.61, 2.9])
def test_bisection_finds_a_synthetic_breaking_budget(true_b):
    calls = []

    def fails_at(b):
        calls.append(b)
        return b >= true_b

    lo, hi, n = bisect_breaking_budget(fails_at, 0.25, 3.0, rel_tol=0.02, max_calls=20)
    assert lo < true_b <= hi and hi - lo <= 0.02 * hi and n == len(calls)


def test_bisection_past_both_ends():
    lo, hi, n = bisect_breaking_budget(lambda b: b >= 5.3, 3.0, math.inf, rel_tol=0.05, max_budget=24.0)
    assert lo < 5.3 <= hi and hi - lo <= 0.05 * hi
    lo, hi, n = bisect_breaking_budget(lambda b: b >= 0.11, 0.0, 0.5, rel_tol=0.05)
    assert lo < 0.11 <= hi and hi - lo <= 0.05 * hi
    lo, hi, n = bisect_breaking_budget(lambda b: False, 3.0, math.inf, max_budget=12.0)
    assert (lo, hi, n) == (12.0, math.inf, 2)  # 6, then 12 = max_budget: it survives the largest budget tried


def test_robustness_radius_median_and_censoring():
    r = robustness_radius([(0.5, 1.0), (1.0, 2.0), (0.0, 0.5), (1.0, 2.0), (2.0, math.inf)])
    assert r["median"] == 2.0 and r["median_lower"] == 1.0 and r["censored"] == 1
    assert r["ci95"][0] <= r["median"] <= r["ci95"][1]
    r = robustness_radius([(2.0, math.inf)] * 3 + [(0.5, 1.0)])
    assert math.isinf(r["median"])


def test_cascade_runs_cheapest_first():
    assert cascade_order({"plan": 90.0, "random": 1.0, "mas": 3.0, "universal": 3.0}) == \
        ["random", "mas", "universal", "plan"]
