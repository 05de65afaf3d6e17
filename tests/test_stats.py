"""Known-answer tests for robust_rl.stats (fast, numpy/pandas only)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from robust_rl import stats
from robust_rl.stats import aggregate

# ----------------------------------------------------------------------------------------- helpers


def _rows(attack: str, returns: list[float], *, agent: str = "ppo", env_id: str = "Hopper-v5",
          spatial: str = "", temporal: str = "", budget: float = 0.0, horizon: int = 0,
          step_budget: float = 0.0, seeds: list[int] | None = None, spent: float = 0.0,
          length: int | list[int] = 1000) -> pd.DataFrame:
    seeds = list(range(len(returns))) if seeds is None else seeds
    n = len(returns)
    return pd.DataFrame({
        "agent": agent, "env_id": env_id, "attack": attack, "spatial": spatial, "temporal": temporal,
        "budget": budget, "horizon": horizon, "step_budget": step_budget, "seed": seeds,
        "return": np.asarray(returns, dtype=float), "length": length,
        "spent_l1": spent, "spent_l2": spent / 2, "clip_loss": 0.0,
        "mass_0": np.full(n, spent), "mass_1": np.zeros(n),
    })


def _frame_2x3() -> pd.DataFrame:
    """2 attacks (none, mas) x 3 seeds, MAS rows listed in reverse seed order."""
    none = _rows("none", [100.0, 110.0, 120.0], length=1000)
    mas = _rows("mas", [70.0, 90.0, 80.0], spatial="l2", budget=3.0, horizon=10, step_budget=0.3,
                seeds=[2, 1, 0], spent=2.5, length=[900, 950, 1000])  # pairs 80/100, 90/110, 70/120
    return pd.concat([mas, none], ignore_index=True)


# ----------------------------------------------------------------------------------------- iqm / iqr


def test_iqm_known_answers() -> None:
    assert stats.iqm(np.arange(1, 9)) == pytest.approx(np.mean([3, 4, 5, 6]))
    assert stats.iqm([1, 2, 3, 4, 100]) == pytest.approx(3.0)  # floor(0.25*5) = 1 cut each side
    assert stats.iqm([5.0, 1.0, 9.0]) == pytest.approx(5.0)  # n < 4: plain mean
    assert stats.iqm([1, 2, 3, 4, 5, 50, 60]) == pytest.approx(12.8)  # floor(1.75) = 1 cut, no rounding up
    x = np.arange(10.0)  # cut 2 each side -> mean(2..7) = 4.5 even after shuffling
    assert stats.iqm(np.random.default_rng(1).permutation(x)) == pytest.approx(4.5)


def test_iqm_axis() -> None:
    x = np.array([[1, 2, 3, 4, 5, 6, 7, 8], [10, 0, 0, 0, 0, 0, 0, -10]], dtype=float)
    np.testing.assert_allclose(stats.iqm(x, axis=-1), [4.5, 0.0])
    np.testing.assert_allclose(stats.iqm(x.T, axis=0), [4.5, 0.0])
    assert stats.iqm(x, axis=None) == pytest.approx(np.mean(np.sort(x.ravel())[4:12]))


def test_iqr_known_answer() -> None:
    assert stats.iqr(np.arange(1, 9)) == pytest.approx(6.25 - 2.75)


# ----------------------------------------------------------------------------------------- bootstrap


def test_bootstrap_constant_is_degenerate() -> None:
    low, high = stats.bootstrap_ci(np.full(17, 2.5))
    assert (low, high) == (2.5, 2.5)


def test_bootstrap_single_value_is_degenerate() -> None:
    assert stats.bootstrap_ci([7.0]) == (7.0, 7.0)


def test_bootstrap_seeded_reproducible_and_covers_mean() -> None:
    x = np.random.default_rng(0).normal(10.0, 2.0, size=50)
    a = stats.bootstrap_ci(x, seed=3)
    assert a == stats.bootstrap_ci(x, seed=3)
    assert a != stats.bootstrap_ci(x, seed=4)
    assert a[0] < x.mean() < a[1]
    # percentile bootstrap of the mean ~ mean +- 1.96 * sd / sqrt(n)
    half = 1.96 * x.std(ddof=1) / np.sqrt(x.size)
    assert a[1] - a[0] == pytest.approx(2 * half, rel=0.2)


@pytest.mark.parametrize(("x", "confidence", "expected"), [
    # mean of 2 draws from {0, 1}: 0, 0.5, 1 with probabilities 1/4, 1/2, 1/4
    ([0.0, 1.0], 0.95, (0.0, 1.0)),
    ([0.0, 1.0], 0.40, (0.5, 0.5)),  # the 30th and 70th percentiles both fall in the 1/2 of mass at 0.5
    # mean of 3 draws from {0, 0, 3} is k ~ Binomial(3, 1/3): P(k <= 0, 1, 2) = 8/27, 20/27, 26/27 (0.963)
    ([0.0, 0.0, 3.0], 0.95, (0.0, 3.0)),  # the 97.5th percentile is above 26/27: k = 3
    ([0.0, 0.0, 3.0], 0.90, (0.0, 2.0)),  # the 95th is below it: k = 2
])
def test_bootstrap_percentiles_of_a_known_bootstrap_distribution(x, confidence, expected) -> None:
    """Resampling with replacement and the percentile levels, on samples whose bootstrap distribution of the mean
    is known exactly; each interval end lies at least 1.2% of the mass (9 standard errors at 20000 resamples)
    away from a step of that distribution, so any seed lands on the same value."""
    for seed in (0, 1):
        assert stats.bootstrap_ci(x, n_boot=20000, confidence=confidence, seed=seed) == expected


def test_bootstrap_ci_narrows_with_n() -> None:
    rng = np.random.default_rng(0)
    widths = [np.subtract(*stats.bootstrap_ci(rng.normal(size=n))[::-1]) for n in (10, 100, 1000)]
    assert widths[0] > widths[1] > widths[2] > 0


def test_bootstrap_confidence_widens_interval() -> None:
    x = np.random.default_rng(2).normal(size=40)
    lo90, hi90 = stats.bootstrap_ci(x, confidence=0.9)
    lo99, hi99 = stats.bootstrap_ci(x, confidence=0.99)
    assert lo99 < lo90 and hi90 < hi99


def test_bootstrap_batched_matches_rowwise_shapes_and_statistics() -> None:
    x = np.random.default_rng(5).normal(size=(3, 4, 30))
    low, high = stats.bootstrap_ci(x, np.median, n_boot=500)
    assert low.shape == high.shape == (3, 4)
    assert np.all(low <= np.median(x, axis=-1)) and np.all(np.median(x, axis=-1) <= high)
    # a statistic without an axis argument takes the per-resample path and gives the same numbers
    lo2, hi2 = stats.bootstrap_ci(x[0, 0], lambda v: float(np.median(v)), n_boot=500, seed=9)
    lo3, hi3 = stats.bootstrap_ci(x[0, 0], np.median, n_boot=500, seed=9)
    assert (lo2, hi2) == pytest.approx((lo3, hi3))


def test_bootstrap_chunked_equals_single_pass(monkeypatch: pytest.MonkeyPatch) -> None:
    x = np.random.default_rng(6).normal(size=20)
    whole = stats.bootstrap_ci(x, n_boot=300, seed=1)
    monkeypatch.setattr(aggregate, "_BOOT_CHUNK_ELEMENTS", 20 * 7)  # 7 resamples per chunk
    assert stats.bootstrap_ci(x, n_boot=300, seed=1) == pytest.approx(whole)


@pytest.mark.parametrize(
    ("x", "kwargs", "match"),
    [
        ([], {}, "empty"),
        ([1.0, np.nan, 2.0], {}, "NaN"),
        ([1.0, 2.0], {"confidence": 1.5}, "confidence"),
        ([1.0, 2.0], {"n_boot": 0}, "n_boot"),
        (["a", "b"], {}, "numeric"),
    ],
)
def test_bootstrap_bad_input(x: list, kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        stats.bootstrap_ci(x, **kwargs)


def test_summarize_known_answers() -> None:
    s = stats.summarize(np.arange(1.0, 9.0), n_boot=200)
    assert s["n"] == 8
    assert s["mean"] == pytest.approx(4.5)
    assert s["std"] == pytest.approx(np.std(np.arange(1.0, 9.0), ddof=1))
    assert (s["q25"], s["median"], s["q75"]) == pytest.approx((2.75, 4.5, 6.25))
    assert s["iqr"] == pytest.approx(3.5) and s["iqm"] == pytest.approx(4.5)
    assert s["ci_low"] < 4.5 < s["ci_high"]
    one = stats.summarize([3.0])
    assert one["n"] == 1 and np.isnan(one["std"]) and one["ci_low"] == one["ci_high"] == 3.0
    with pytest.raises(ValueError, match="1-D"):
        stats.summarize(np.ones((2, 2)))


# ----------------------------------------------------------------------------------------- paired differences


def test_paired_differences_order_invariant() -> None:
    att = pd.DataFrame({"seed": [0, 1, 2, 3], "return": [10.0, 20.0, 30.0, 40.0]})
    nom = pd.DataFrame({"seed": [0, 1, 2, 3], "return": [11.0, 25.0, 27.0, 50.0]})
    expected = np.array([-1.0, -5.0, 3.0, -10.0])
    np.testing.assert_allclose(stats.paired_differences(att, nom), expected)
    shuffled_att = att.sample(frac=1.0, random_state=1)
    shuffled_nom = nom.sample(frac=1.0, random_state=2)
    assert not shuffled_att["seed"].is_monotonic_increasing
    np.testing.assert_allclose(stats.paired_differences(shuffled_att, shuffled_nom), expected)


def test_paired_differences_multi_key() -> None:
    att = pd.DataFrame({"env_id": ["b", "a"], "seed": [0, 0], "return": [5.0, 1.0]})
    nom = pd.DataFrame({"env_id": ["a", "b"], "seed": [0, 0], "return": [0.0, 2.0]})
    np.testing.assert_allclose(stats.paired_differences(att, nom, on=("env_id", "seed")), [1.0, 3.0])


def test_paired_differences_errors() -> None:
    nom = pd.DataFrame({"seed": [0, 1, 2], "return": [1.0, 2.0, 3.0]})
    with pytest.raises(ValueError, match=r"missing from nominal: \[7\]"):
        stats.paired_differences(pd.DataFrame({"seed": [0, 1, 7], "return": [1.0, 2.0, 3.0]}), nom)
    with pytest.raises(ValueError, match=r"missing from attacked: \[2\]"):
        stats.paired_differences(pd.DataFrame({"seed": [0, 1], "return": [1.0, 2.0]}), nom)
    with pytest.raises(ValueError, match=r"duplicate key.*\[1\]"):
        stats.paired_differences(pd.DataFrame({"seed": [0, 1, 1, 2], "return": [1.0] * 4}), nom)
    with pytest.raises(ValueError, match="missing column.*'return'"):
        stats.paired_differences(pd.DataFrame({"seed": [0, 1, 2]}), nom)
    with pytest.raises(ValueError, match=r"nominal\['return'\] has 1 NaN"):
        stats.paired_differences(nom, nom.assign(**{"return": [1.0, np.nan, 3.0]}))


# ----------------------------------------------------------------------------------------- cell table


def test_cell_table_hand_computed() -> None:
    df = _frame_2x3()
    t = stats.cell_table(df, n_boot=500)
    assert list(t["attack"]) == ["mas", "none"]  # sorted by keys
    mas, none = t.iloc[0], t.iloc[1]
    assert mas["n"] == none["n"] == 3
    assert mas["mean"] == pytest.approx(80.0) and none["mean"] == pytest.approx(110.0)
    assert mas["median"] == pytest.approx(80.0)
    # paired on seed: (80-100, 90-110, 70-120) = (-20, -20, -50) -> mean -30
    assert mas["degradation_mean"] == pytest.approx(-30.0)
    assert mas["nominal_mean"] == pytest.approx(110.0)
    assert mas["relative_degradation"] == pytest.approx(-30.0 / 110.0)
    assert -50.0 <= mas["degradation_ci_low"] < -30.0 < mas["degradation_ci_high"] <= -20.0
    # the interval is the bootstrap of the seed-ordered paired differences (positional pairing would differ)
    expected_ci = stats.bootstrap_ci(np.array([-20.0, -20.0, -50.0]), n_boot=500, seed=0)
    assert (mas["degradation_ci_low"], mas["degradation_ci_high"]) == pytest.approx(expected_ci)
    assert mas["std"] == pytest.approx(10.0) and mas["iqm"] == pytest.approx(80.0)
    assert none["degradation_mean"] == 0.0
    assert none["degradation_ci_low"] == none["degradation_ci_high"] == 0.0
    assert none["relative_degradation"] == 0.0
    assert mas["spent_l1_mean"] == pytest.approx(2.5) and mas["spent_l2_mean"] == pytest.approx(1.25)
    assert mas["length_mean"] == pytest.approx(950.0) and none["spent_l1_mean"] == 0.0
    assert (mas["budget"], mas["horizon"], mas["step_budget"], mas["spatial"]) == (3.0, 10, 0.3, "l2")


def test_cell_table_deterministic_under_row_shuffle() -> None:
    df = _frame_2x3()
    a = stats.cell_table(df, n_boot=300)
    b = stats.cell_table(df.sample(frac=1.0, random_state=3), n_boot=300)
    pd.testing.assert_frame_equal(a, b)


def test_cell_table_zero_nominal_gives_nan_relative() -> None:
    df = pd.concat([_rows("none", [-1.0, 1.0]), _rows("random", [-3.0, 0.0], spatial="linf", budget=1.0,
                                                        horizon=5, step_budget=0.2)], ignore_index=True)
    t = stats.cell_table(df, n_boot=100).set_index("attack")
    assert t.loc["random", "degradation_mean"] == pytest.approx(-1.5)
    assert np.isnan(t.loc["random", "relative_degradation"])
    assert np.isnan(t.loc["none", "relative_degradation"])


def test_cell_table_relative_uses_abs_of_negative_nominal() -> None:
    df = pd.concat([_rows("none", [-100.0, -100.0]), _rows("mas", [-150.0, -130.0], spatial="l1", budget=1.0,
                                                            horizon=2, step_budget=0.5)], ignore_index=True)
    t = stats.cell_table(df, n_boot=100).set_index("attack")
    assert t.loc["mas", "degradation_mean"] == pytest.approx(-40.0)
    assert t.loc["mas", "relative_degradation"] == pytest.approx(-0.4)  # a drop stays negative


def test_cell_table_without_baseline() -> None:
    df = _rows("mas", [1.0, 3.0], spatial="l1", budget=1.0, horizon=2)
    t = stats.cell_table(df, baseline=None, n_boot=50)
    assert len(t) == 1 and t.loc[0, "mean"] == pytest.approx(2.0)
    assert "degradation_mean" not in t.columns


def test_cell_table_errors() -> None:
    df = _frame_2x3()
    with pytest.raises(ValueError, match="empty"):
        stats.cell_table(df.iloc[:0])
    with pytest.raises(ValueError, match=r"missing column.*'spent_l1'"):
        stats.cell_table(df.drop(columns="spent_l1"))
    with pytest.raises(ValueError, match=r"df\['spatial'\] has 1 NaN.*keep_default_na=False"):
        stats.cell_table(df.assign(spatial=df["spatial"].where(df.index != 4, np.nan)))
    with pytest.raises(ValueError, match=r"no baseline rows.*env_id='Hopper-v5'"):
        stats.cell_table(df[df["attack"] == "mas"])
    with pytest.raises(ValueError, match=r"missing from nominal: \[9\]"):
        stats.cell_table(df.assign(seed=df["seed"].where(df.index != 0, 9)))


def test_cell_table_nan_value_error() -> None:
    df = _frame_2x3()
    df.loc[4, "return"] = np.nan
    with pytest.raises(ValueError, match=r"df\['return'\] has 1 NaN.*index 4"):
        stats.cell_table(df)


# ----------------------------------------------------------------------------------------- LAS - MAS


def _las_mas_frame() -> pd.DataFrame:
    common = {"spatial": "l2", "budget": 2.0, "horizon": 4}
    parts = [
        _rows("none", [100.0, 100.0, 100.0]),
        _rows("mas", [60.0, 70.0, 80.0], step_budget=0.5, **common),
        _rows("las", [50.0, 40.0, 90.0], temporal="l1", seeds=[0, 2, 1], **common),  # diffs -10, -40, +20
        _rows("las", [55.0, 65.0, 75.0], temporal="l2", **common),  # diffs -5 each
        _rows("las", [1.0, 2.0, 3.0], temporal="l1", spatial="linf", budget=2.0, horizon=4),  # no MAS partner
        _rows("mas", [0.0, 0.0, 0.0], spatial="l2", budget=9.0, horizon=4, step_budget=2.25),  # no LAS
    ]
    return pd.concat(parts, ignore_index=True)


def test_las_minus_mas_hand_computed_and_skips_unpartnered() -> None:
    with pytest.warns(UserWarning, match="skipped 1 LAS cell"):
        t = stats.las_minus_mas(_las_mas_frame(), n_boot=500)
    assert list(zip(t["spatial"], t["temporal"], strict=True)) == [("l2", "l1"), ("l2", "l2")]
    l1, l2 = t.iloc[0], t.iloc[1]
    assert l1["n"] == l2["n"] == 3
    assert l1["diff_mean"] == pytest.approx(-10.0)
    assert l1["las_mean"] == pytest.approx(60.0) and l1["mas_mean"] == pytest.approx(70.0)
    assert -40.0 <= l1["ci_low"] < l1["diff_mean"] < l1["ci_high"] <= 20.0
    expected_ci = stats.bootstrap_ci(np.array([-10.0, 20.0, -40.0]), n_boot=500, seed=0)  # seeds 0, 1, 2
    assert (l1["ci_low"], l1["ci_high"]) == pytest.approx(expected_ci)
    assert l2["diff_mean"] == pytest.approx(-5.0) and l2["ci_low"] == l2["ci_high"] == pytest.approx(-5.0)
    assert t.attrs["skipped"] == [{"agent": "ppo", "env_id": "Hopper-v5", "spatial": "linf", "temporal": "l1",
                                   "budget": 2.0, "horizon": 4}]


def test_las_minus_mas_no_las_rows_is_empty() -> None:
    t = stats.las_minus_mas(_rows("none", [1.0, 2.0]))
    assert t.empty and "diff_mean" in t.columns


def test_las_minus_mas_errors() -> None:
    df = _las_mas_frame()
    with pytest.raises(ValueError, match="missing column.*'temporal'"):
        stats.las_minus_mas(df.drop(columns="temporal"))
    dup = pd.concat([df, _rows("mas", [1.0, 2.0, 3.0], spatial="l2", budget=2.0, horizon=4, step_budget=0.7)])
    with pytest.raises(ValueError, match="pairing with its 'mas' partner failed.*duplicate"):
        stats.las_minus_mas(dup)


# ----------------------------------------------------------------------------------------- mass shares


def test_mass_shares_normalises_and_nan_for_zero() -> None:
    df = pd.DataFrame({"seed": [0, 1, 2], "attack": ["mas", "las", "none"],
                       "mass_1": [1.0, 0.0, 0.0], "mass_0": [3.0, 2.0, 0.0], "mass_2": [0.0, 2.0, 0.0]},
                      index=[10, 11, 12])
    s = stats.mass_shares(df)
    assert list(s.index) == [10, 11, 12]
    np.testing.assert_allclose(s.loc[10, ["share_0", "share_1", "share_2"]], [0.75, 0.25, 0.0])
    np.testing.assert_allclose(s.loc[11, ["share_0", "share_1", "share_2"]], [0.5, 0.0, 0.5])
    assert s.loc[12, ["share_0", "share_1", "share_2"]].isna().all()
    np.testing.assert_allclose(s["mass_total"], [4.0, 4.0, 0.0])
    assert list(s["attack"]) == ["mas", "las", "none"]


def test_mass_shares_errors() -> None:
    with pytest.raises(ValueError, match="no mass_"):
        stats.mass_shares(pd.DataFrame({"seed": [0]}))
    with pytest.raises(ValueError, match=r"missing mass_\[1\]"):
        stats.mass_shares(pd.DataFrame({"mass_0": [1.0], "mass_2": [1.0]}))
    with pytest.raises(ValueError, match=">= 0"):
        stats.mass_shares(pd.DataFrame({"mass_0": [1.0], "mass_1": [-1.0]}))
    with pytest.raises(ValueError, match=r"df\['mass_1'\] has 1 NaN"):
        stats.mass_shares(pd.DataFrame({"mass_0": [1.0], "mass_1": [np.nan]}))
