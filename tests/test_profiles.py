"""Known answers for robust_rl.stats.profiles: probability of improvement and performance profiles."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import mannwhitneyu

from robust_rl.stats.profiles import performance_profile, probability_of_improvement


def test_poi_hand_computed() -> None:
    assert probability_of_improvement([[2.0, 3.0]], [[1.0, 1.0]])["poi"] == 1.0
    assert probability_of_improvement([[1.0, 1.0]], [[2.0, 3.0]])["poi"] == 0.0
    # pairs (1,1)=0.5, (1,3)=0, (2,1)=1, (2,3)=0 -> 1.5 / 4
    assert probability_of_improvement([[1.0, 2.0]], [[1.0, 3.0]])["poi"] == pytest.approx(0.375)
    same = np.arange(10.0)
    r = probability_of_improvement([same], [same])
    assert r["poi"] == pytest.approx(0.5) and r["ci_low"] < 0.5 < r["ci_high"]


def test_poi_matches_mann_whitney_averaged_over_tasks() -> None:
    rng = np.random.default_rng(0)
    x, y = rng.normal(size=(3, 20)), rng.normal(0.5, size=(3, 20))
    expected = np.mean([mannwhitneyu(a, b).statistic / 400 for a, b in zip(x, y)])
    r = probability_of_improvement(x, y, n_boot=300)
    assert r["poi"] == pytest.approx(expected) and r["tasks"] == 3
    assert r["ci_low"] < r["poi"] < r["ci_high"]
    flipped = probability_of_improvement(y, x, n_boot=300)
    assert flipped["poi"] == pytest.approx(1.0 - expected)  # no ties: P(Y > X) = 1 - P(X > Y)


def test_poi_interval_is_the_stratified_bootstrap() -> None:
    """Reference: every (agent, task) sample resampled on its own, in order x_0.., y_0.., from one rng."""
    rng = np.random.default_rng(1)
    x, y = [rng.normal(size=6), rng.normal(size=4)], [rng.normal(size=5), rng.normal(size=7)]
    ref = np.random.default_rng(42)
    draws = [s[ref.integers(0, s.size, size=(200, s.size))] for s in (*x, *y)]
    boots = np.mean([(draws[i][:, :, None] > draws[2 + i][:, None, :]).mean(axis=(1, 2))
                     + 0.5 * (draws[i][:, :, None] == draws[2 + i][:, None, :]).mean(axis=(1, 2))
                     for i in range(2)], axis=0)
    r = probability_of_improvement(x, y, n_boot=200, seed=42)
    assert (r["ci_low"], r["ci_high"]) == pytest.approx(tuple(np.percentile(boots, [2.5, 97.5])))


def test_performance_profile_known_answers() -> None:
    scores = np.array([[0.0, 0.5, 1.0, 1.5], [0.2, 0.2, 0.2, 2.0]])
    p = performance_profile(scores, [0.1, 0.6, 1.9], n_boot=200)
    # task 0: 3/4, 2/4, 0/4; task 1: 4/4, 1/4, 1/4 -> means
    np.testing.assert_allclose(p["profile"], [0.875, 0.375, 0.125])
    assert np.all(np.diff(p["profile"]) <= 0)
    assert np.all(p["ci_low"] <= p["profile"]) and np.all(p["profile"] <= p["ci_high"])
    one = performance_profile([[0.3]], [0.0, 0.5])  # a single run: the point estimate, no interval
    np.testing.assert_array_equal(one["ci_low"], [1.0, 0.0])


def test_errors_name_the_problem() -> None:
    with pytest.raises(ValueError, match="same budgets"):
        probability_of_improvement([[1.0, 2.0]], [[1.0], [2.0]])
    with pytest.raises(ValueError, match="no tasks"):
        performance_profile([], [0.0])
    with pytest.raises(ValueError, match="NaN"):
        performance_profile([[1.0, np.nan]], [0.0])
    with pytest.raises(ValueError, match="confidence"):
        probability_of_improvement([[1.0, 2.0]], [[1.0, 3.0]], confidence=2.0)
