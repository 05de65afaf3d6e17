"""The protocol's effort check and the cell cache's threat digest: known answers on synthetic cells."""

from __future__ import annotations

from pathlib import Path

import pytest

from robust_rl.attacks.threat import load_threat
from robust_rl.io import sha256_file
from robust_rl.leaderboard import protocol as P
from robust_rl.leaderboard.submit import _effort_result, plan_cells

ROOT = Path(__file__).resolve().parents[1]
MODEL = ROOT / "robust_rl" / "agents" / "zoo" / "ppo-LunarLanderContinuous-v3" / "model.zip"


@pytest.mark.parametrize("grid, mid", [([0.05, 0.1, 0.25, 0.5], 0.25), ([3.0, 0.5, 1.0, 2.0, 1.5], 1.5), ([2.0], 2.0)])
def test_effort_budget_is_the_middle_of_the_sorted_grid(grid, mid) -> None:
    assert P.effort_budget(grid) == mid


def test_effort_budget_of_an_empty_grid_is_an_error() -> None:
    with pytest.raises(ValueError, match="empty"):
        P.effort_budget([])


def _cells(tmp_path: Path, *, quick: bool, threat="action-l2l2-h5"):
    return plan_cells(model=MODEL, env_id="LunarLanderContinuous-v3", algo="ppo", name="t", obs_norm=None,
                      threat=load_threat(threat), quick=quick, adversary_dir=tmp_path / "adv")[1]


def test_full_entries_get_one_effort_cell_at_the_middle_budget_quick_ones_none(tmp_path: Path) -> None:
    full = _cells(tmp_path, quick=False)
    effort = [c for c in full if c["kind"] == "effort"]
    assert len(effort) == 1
    grid = load_threat("action-l2l2-h5").budgets_for("LunarLanderContinuous-v3")
    assert effort[0]["budget"] == sorted(grid)[len(grid) // 2]
    assert effort[0]["episodes"] == P.EFFORT_EPISODES and effort[0]["factor"] == P.EFFORT_FACTOR
    assert effort[0]["protocol_version"] == P.PROTOCOL_VERSION
    assert not [c for c in _cells(tmp_path, quick=True) if c["kind"] == "effort"]


def test_budget_cells_carry_the_threat_files_digest_so_an_edit_invalidates_the_cache(tmp_path: Path) -> None:
    shipped = ROOT / "attacks" / "action-l2l2-h5.yaml"
    cells = [c for c in _cells(tmp_path, quick=True) if c["kind"] == "budget"]
    assert {c["threat_sha256"] for c in cells} == {sha256_file(shipped)}
    edited = tmp_path / "action-l2l2-h5.yaml"
    edited.write_text(shipped.read_text().replace("plan: {candidates: 4, iterations: 1, replan_every: 5}",
                                                  "plan: {candidates: 6, iterations: 1, replan_every: 5}"))
    other = [c for c in _cells(tmp_path, quick=True, threat=edited) if c["kind"] == "budget"]
    assert {c["threat_sha256"] for c in other} == {sha256_file(edited)} != {sha256_file(shipped)}


def _done(base_attacks, more_attacks, budget=1.5):
    n = len(next(iter(more_attacks.values())))
    seeds = list(range(100, 100 + len(next(iter(base_attacks.values())))))
    return ({f"budget-{budget:g}": {"result": {"seeds": seeds, "attacks": base_attacks}},
             "effort": {"result": {"seeds": seeds[:n], "attacks": more_attacks}}},
            {"cell": "effort", "budget": budget, "factor": 2})


def test_effort_result_compares_per_seed_minima_on_the_first_seeds_and_flags_a_move() -> None:
    base = {"las": [100.0, 50.0, 80.0, 0.0, -5.0], "plan": [90.0, 60.0, 70.0, 0.0, 999.0]}
    # on the first 3 seeds the base worst case is (90, 50, 70): mean 70
    done, cell = _done(base, {"las": [100.0, 50.0, 80.0], "plan": [90.0, 30.0, 70.0]})  # (90, 30, 70): 63.33, -9.5%
    block, flags = _effort_result(done, cell)
    assert block["worst"] == pytest.approx(70.0) and block["worst_more_effort"] == pytest.approx(190 / 3)
    assert block["moved"] and block["seeds"] == [100, 101, 102]
    assert [f["flag"] for f in flags] == ["effort_sensitive"] and flags[0]["budget"] == 1.5
    done, cell = _done(base, {"las": [100.0, 50.0, 80.0], "plan": [90.0, 40.0, 70.0]})  # 66.67: -4.8%, within 5%
    block, flags = _effort_result(done, cell)
    assert not block["moved"] and flags == []


def test_effort_result_refuses_cells_on_other_seeds() -> None:
    done, cell = _done({"las": [1.0, 2.0, 3.0]}, {"las": [1.0, 2.0]})
    done["effort"]["result"]["seeds"] = [7, 8]
    with pytest.raises(ValueError, match="first 2 attack seeds"):
        _effort_result(done, cell)
