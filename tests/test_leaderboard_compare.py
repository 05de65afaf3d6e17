"""``robust-rl leaderboard compare``: hardened vs vanilla from two entries, known answers on built entries."""

from __future__ import annotations

import json

import numpy as np
import pytest
from entry_fixtures import protocol_entry

from robust_rl.cli import main
from robust_rl.leaderboard import normalise
from robust_rl.leaderboard.compare import compare_entries_pair, format_comparison
from robust_rl.leaderboard.protocol import protocol_seeds

GRID = (0.05, 0.1, 0.25, 0.5)


def _entry(name, clean, worst, *, quick=False, grid=GRID, shift=0.0):
    seeds = protocol_seeds(quick=quick)
    n = len(seeds["attack"])
    noise = np.linspace(-10, 10, n)  # the same per-seed pattern in every entry: paired differences are constant
    cells = [{"budget": b, "attacks": {"las": list(w + 100 + noise), "universal": list(w + noise + shift)}}
             for b, w in zip(grid, worst)]
    # the suite's other attacks are added weaker than these two (worst cases unchanged), so that the files
    # written below are entries a re-run could have written
    return protocol_entry(name, env_id="Hopper-v5", quick=quick, cells=cells,
                          clean_returns=list(np.full(len(seeds["clean"]), clean)))


HARD = _entry("hardened", 3400.0, [3300.0, 2500.0, 1200.0, 700.0])
VAN = _entry("vanilla", 3510.0, [3200.0, 1000.0, 550.0, 366.0])


def test_known_answers_of_a_paired_comparison() -> None:
    c = compare_entries_pair(HARD, VAN)
    mid = c["middle"]
    assert mid["budget"] == 0.25 and mid["ratio"] == pytest.approx(1200 / 550)
    assert mid["degradation_a"] == pytest.approx(2200) and mid["degradation_b"] == pytest.approx(2960)
    assert mid["degradation_ratio"] == pytest.approx(2200 / 2960)
    for x, a, b in zip(c["budgets"], HARD["budgets"], VAN["budgets"]):
        d = a["worst"]["mean"] - b["worst"]["mean"]
        assert x["diff_ci95"] == pytest.approx([d, d])  # a constant paired difference has a zero-width CI
    auc = lambda w: float(np.mean(normalise("Hopper-v5", np.array(w))))  # noqa: E731
    assert c["auc"]["a"] == pytest.approx(auc([3300, 2500, 1200, 700]))
    assert c["auc"]["ratio"] == pytest.approx(c["auc"]["a"] / c["auc"]["b"])
    assert c["poi"]["poi"] > 0.5 and c["clean"]["within_10pct"]  # 3400 vs 3510: 3.1% lower
    t = c["targets"]
    assert t["middle_worst_2x"] and not t["middle_half_degradation"] and t["robustness_met"]
    assert t["auc_2x"] == (c["auc"]["ratio"] >= 2)


def test_reversed_comparison_and_targets_not_met() -> None:
    c = compare_entries_pair(VAN, HARD)
    assert c["middle"]["ratio"] == pytest.approx(550 / 1200) and c["poi"]["poi"] < 0.5
    assert not c["targets"]["robustness_met"]


def test_clean_far_off_is_reported() -> None:
    low = _entry("low", 2000.0, [1900.0, 1800.0, 1200.0, 900.0])
    assert not compare_entries_pair(low, VAN)["targets"]["clean_within_10pct"]


@pytest.mark.parametrize("clean, ok", [(3159.5, True), (3158.0, False), (4100.0, True)])
def test_clean_check_is_one_sided(clean, ok) -> None:
    # vanilla 3510: at most 10% lower (351) passes, 3158 is 10.03% lower; a clean return 17% higher passes
    a = _entry("a", clean, [3300.0, 2500.0, 1200.0, 700.0])
    c = compare_entries_pair(a, VAN)
    assert c["targets"]["clean_within_10pct"] is ok and c["clean"]["within_10pct"] is ok


@pytest.mark.parametrize("other, match", [
    (_entry("q", 3000.0, [1, 2, 3, 4], quick=True), "different seeds"),
    (_entry("g", 3000.0, [1, 2, 3], grid=(0.1, 0.2, 0.3)), "budget grids differ"),
])
def test_incomparable_entries_are_refused(other, match) -> None:
    with pytest.raises(ValueError, match=match):
        compare_entries_pair(other, VAN)


def test_other_track_is_refused() -> None:
    other = dict(VAN, track="Walker2d-v5__action-l2l2-h5")
    with pytest.raises(ValueError, match="compare entries of one track"):
        compare_entries_pair(HARD, other)


def test_cli_compare_prints_the_table_and_json(tmp_path, capsys) -> None:
    track = tmp_path / HARD["track"]
    track.mkdir()
    pa, pb = track / "hardened.json", track / "vanilla.json"
    pa.write_text(json.dumps(HARD))
    pb.write_text(json.dumps(VAN))
    assert main(["leaderboard", "compare", str(pa), str(pb)]) == 0
    out = capsys.readouterr().out
    assert "hardened vs vanilla" in out and "| worst B=0.25 | 1200.0 | 550.0 | 2.18× |" in out
    assert main(["leaderboard", "compare", str(pa), str(pb), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["middle"]["budget"] == 0.25
    assert format_comparison(compare_entries_pair(HARD, VAN)).startswith("**hardened vs vanilla**")


# -- protocol 4's reading: floored AUC, robust success, the median seed ---------------------------------------
def _floored_auc(worst_means) -> float:
    """Brute force: every seed's nested, floored normalised worst case, averaged over budgets and seeds."""
    n = len(protocol_seeds(quick=False)["attack"])
    noise = np.linspace(-10, 10, n)
    w = np.array([[m + e for e in noise] for m in worst_means])
    w = np.array([[min(w[j, i] for j in range(k + 1)) for i in range(n)] for k in range(len(w))])
    from robust_rl.leaderboard.normalise import constants

    k = constants("Hopper-v5")
    norm = (w - k["r_low"]) / (k["r_ref"] - k["r_low"])
    return float(np.maximum(norm, 0).mean())


def test_floored_auc_and_success_rates_have_known_answers() -> None:
    c = compare_entries_pair(HARD, VAN)
    f = c["floored"]
    assert f["auc"]["a"] == pytest.approx(_floored_auc([3300, 2500, 1200, 700]))
    assert f["auc"]["b"] == pytest.approx(_floored_auc([3200, 1000, 550, 366]))
    # failure return 1000 on Hopper; per-seed noise is linspace(-10, 10, 20): 10 of 20 seeds of the vanilla
    # 1000 cell are at or above it
    assert [x["a"] for x in f["success"]] == [1.0, 1.0, 1.0, 0.0]
    assert [x["b"] for x in f["success"]] == [1.0, 0.5, 0.0, 0.0]
    assert not any(x["significantly_below"] for x in f["success"])
    ratio = f["auc"]["a"] / f["auc"]["b"]
    assert c["targets"]["floored_auc_target"] == (ratio >= 2.0) and c["targets"]["success_not_below"]
    text = format_comparison(c)
    assert "| B=0.1 | 1.00 | 0.50 |" in text and "Floored robust AUC" in text


def test_a_success_rate_below_the_baselines_is_caught() -> None:
    brittle = _entry("brittle", 3500.0, [900.0, 3000.0, 3000.0, 3000.0])  # fails the smallest budget everywhere
    c = compare_entries_pair(brittle, VAN)
    first = c["floored"]["success"][0]
    assert (first["a"], first["b"]) == (0.0, 1.0) and first["significantly_below"]
    assert not c["targets"]["success_not_below"] and not c["targets"]["hardening_met"]
    # nested: a seed broken at 0.05 stays broken at every larger budget, so the floored AUC sees 900 everywhere
    assert c["floored"]["auc"]["a"] == pytest.approx(_floored_auc([900, 900, 900, 900]))


def test_median_entry_is_the_median_floored_auc() -> None:
    from robust_rl.leaderboard.compare import floored_auc, median_entry

    a = _entry("a", 3500.0, [3300.0, 2000.0, 1000.0, 500.0])
    b = _entry("b", 3500.0, [3300.0, 3000.0, 2000.0, 900.0])
    d = _entry("d", 3500.0, [3300.0, 1000.0, 600.0, 400.0])
    assert floored_auc(d) < floored_auc(a) < floored_auc(b)
    assert median_entry([b, d, a])["name"] == "a"
    assert median_entry([b, a])["name"] == "a"  # the lower median of two
    with pytest.raises(ValueError, match="several tracks"):
        median_entry([a, dict(b, track="Walker2d-v5__action-l2l2-h5")])
