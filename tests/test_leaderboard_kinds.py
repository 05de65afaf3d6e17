"""Kind tracks (PR-MDP, NR-MDP) on the leaderboard: a quick submit of an untrained Hopper agent through the real
cells, its numbers recomputed by hand, ``verify`` bit for bit, the cross-threat table, and the main track untouched.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from robust_rl.errors import UserError
from robust_rl.leaderboard import load_entry, write_entry
from robust_rl.leaderboard import protocol as P
from robust_rl.leaderboard.entry import schema, validate_entry
from robust_rl.leaderboard.validate import check_entry_consistency
from tests.entry_fixtures import protocol_entry

ROOT = Path(__file__).resolve().parents[1]
BOARD = ROOT / "results" / "leaderboard"
ENV = "Hopper-v5"
TRACK = f"{ENV}__pr-mdp"


@pytest.fixture(scope="module")
def submitted(tiny_models, tmp_path_factory) -> dict:
    """A quick pr-mdp entry of an untrained Hopper PPO (every cell in the sandbox, as `leaderboard submit` runs)."""
    from robust_rl.leaderboard.submit import submit

    tmp = tmp_path_factory.mktemp("kinds")
    model = tiny_models("ppo", ENV)
    path = submit(model, env_id=ENV, algo="ppo", name="tiny", threat="attacks/pr-mdp.yaml", quick=True,
                  out=tmp / "board", work_dir=tmp / "work")
    return {"path": path, "model": model, "tmp": tmp, "entry": json.loads(path.read_text())}


def _table(cell: dict) -> np.ndarray:
    return np.array([[math.nan if r is None else r for r in s["returns"]] for s in cell["attacks"].values()])


def test_a_quick_kind_submit_writes_a_schema_valid_entry(submitted) -> None:
    from jsonschema import Draft202012Validator

    e, path = submitted["entry"], submitted["path"]
    assert path == submitted["tmp"] / "board" / TRACK / "tiny.json"
    assert not list(Draft202012Validator(schema()).iter_errors(e))
    assert load_entry(path) == e  # schema, arithmetic and a re-run's consistency checks
    grid = [0.005, 0.01, 0.02, 0.05, 0.1]  # attacks/pr-mdp.yaml, Hopper-v5
    assert [b["budget"] for b in e["budgets"]] == grid and e["track"] == TRACK and e["quick"]
    suite = {"random": {}, "universal": {"fit_episodes": 2}, "learned": {"units": "unit"}}
    assert e["threat_model"] == {"name": "pr-mdp", "kind": "pr-mdp", "suite": suite, "budgets": grid,
                                 "file": "attacks/pr-mdp.yaml", "sha256": e["threat_model"]["sha256"]}
    assert e["adversary"] == {"timesteps": 1024, "seed": P.ADVERSARY_SEED} and e["effort"] is None
    assert all(list(b["attacks"]) == ["random", "universal", "learned"] for b in e["budgets"])  # CASCADE_ORDER
    assert e["survival"]["failure_return"] == 1000.0 and e["robust_auc"]["floored"] is True
    learned = e["attack_configs"]["0.005"]["learned"]["adversary"]
    assert learned["units"] == "unit" and learned["policy_config"]["adversary"] == "<work>/adversary"


def test_the_worst_case_is_the_nested_per_seed_minimum_of_the_attacks_that_ran(submitted) -> None:
    """Per budget, the minimum over the attacks that ran on each seed (the cascade's nulls left out), then the running
    minimum over the budgets up to this one (protocol 4 nests budgets); the cascade skipped exactly the seeds whose
    worst case so far was at or below R_low."""
    e = submitted["entry"]
    r_low = json.loads((ROOT / "robust_rl" / "leaderboard" / "constants.json").read_text())["envs"][ENV]["r_low"]
    running = None
    for cell in e["budgets"]:
        table = _table(cell)
        so_far = np.full(table.shape[1], np.inf)
        for row in table:  # the cascade, by hand: an attack runs where the minimum before it is above R_low
            assert np.array_equal(np.isnan(row), ~(so_far > r_low))
            so_far = np.where(np.isnan(row), so_far, np.minimum(so_far, row))
        own = np.nanmin(table, axis=0)
        running = own if running is None else np.minimum(running, own)
        assert cell["worst"]["returns"] == [float(x) for x in running]
        for j, (winner, budget) in enumerate(zip(cell["worst"]["winner_per_seed"],
                                                 cell["worst"]["witness_budget_per_seed"])):
            at = next(c for c in e["budgets"] if c["budget"] == budget)
            assert at["attacks"][winner]["returns"][j] == running[j]


def test_the_floored_auc_and_success_rates_are_the_hand_computation(submitted) -> None:
    e = submitted["entry"]
    c = json.loads((ROOT / "robust_rl" / "leaderboard" / "constants.json").read_text())["envs"][ENV]
    w = np.array([b["worst"]["returns"] for b in e["budgets"]])
    norm = np.maximum((w - c["r_low"]) / (c["r_ref"] - c["r_low"]), 0.0)
    assert math.isclose(e["robust_auc"]["mean"], float(norm.mean()), rel_tol=1e-12, abs_tol=1e-15)
    assert e["robust_auc"]["per_budget"] == pytest.approx(list(norm.mean(axis=1)), rel=1e-12, abs=1e-15)
    assert e["survival"]["success_rate"] == [float(np.mean(row >= 1000.0)) for row in w]
    assert e["clean"]["mean"] == pytest.approx(float(np.mean(e["clean"]["returns"])), rel=1e-12)


def test_verify_reproduces_the_kind_entry_bit_for_bit(submitted) -> None:
    from robust_rl.leaderboard.submit import verify

    res = verify(submitted["path"], model=submitted["model"], work_dir=submitted["tmp"] / "verify")
    assert res["ok"] and res["mode"] == "same platform" and res["exact"]["identical"], res["exact"]


def test_an_edited_kind_entry_is_refused(submitted) -> None:
    e = submitted["entry"]
    for mutate, match in [
        (lambda x: x["threat_model"].update(kind="nr-mdp"), "threat_model.kind"),
        (lambda x: x["adversary"].update(timesteps=5), "adversary.timesteps"),
        (lambda x: x["budgets"][0]["attacks"]["random"]["returns"].__setitem__(0, 1.0), "budgets"),
        (lambda x: x.update(protocol_version="3"), "protocol 4"),
    ]:
        bad = json.loads(json.dumps(e))
        mutate(bad)
        with pytest.raises(UserError, match=match) as info:
            validate_entry(bad)
            check_entry_consistency(bad)
        assert "\n" not in str(info.value)


def test_kind_cells_key_on_what_changes_a_number_and_the_main_tracks_cells_are_as_before(tmp_path) -> None:
    from robust_rl.attacks.threat import load_threat
    from robust_rl.leaderboard.submit import plan_cells

    model = ROOT / "robust_rl" / "agents" / "zoo" / "ppo-Hopper-v5" / "model.zip"
    common = {"model": model, "env_id": ENV, "algo": "ppo", "name": "m", "obs_norm": None, "quick": False,
              "adversary_dir": tmp_path / "adv", "code": {"version": "x", "commit": "y"}}
    adv, cells = plan_cells(threat=load_threat("attacks/pr-mdp.yaml"), **common)
    assert adv["threat_kind"] == "pr-mdp" and adv["budgets"] == [0.005, 0.01, 0.02, 0.05, 0.1]
    assert adv["timesteps"] == 200_000 and adv["trainer"]["ppo_kwargs"]["n_steps"] == 512
    assert set(adv["trainer"]) == {"n_envs", "checkpoints", "select_episodes", "ppo_kwargs", "policy_kwargs", "init",
                                   "init_episodes", "init_max_steps"}
    assert adv["trainer"]["init"] == "universal"  # the ā adversary starts at the universal search's best constant
    assert [c["cell"] for c in cells] == ["clean", *[f"budget-{b:g}" for b in adv["budgets"]], "effort"]
    for c in cells[1:]:
        assert c["threat_kind"] == "pr-mdp" and c["threat_sha256"] and c["attacks"] == ["random", "universal",
                                                                                     "learned"]
        assert c["cascade_below"] == P.cascade_threshold(ENV)
    assert cells[-1]["budget"] == 0.02 and cells[-1]["factor"] == P.EFFORT_FACTOR
    quick, _ = plan_cells(threat=load_threat("attacks/pr-mdp.yaml"), **{**common, "quick": True})
    nr, _ = plan_cells(threat=load_threat("attacks/nr-mdp.yaml"), **common)
    assert quick["timesteps"] != adv["timesteps"] and nr["threat_kind"] == "nr-mdp" and nr != adv
    # the δ track: the keys its cells always had, and none of the kind track's
    main, main_cells = plan_cells(threat=load_threat(P.DEFAULT_THREAT), **common)
    base = {"model", "model_sha256", "env_id", "algo", "name", "obs_norm", "obs_norm_sha256", "quick",
            "protocol_version", "threat_sha256", "code", "prev_action"}
    assert set(main) == base | {"cell", "kind", "budgets", "horizon", "spatial", "temporal", "seed", "timesteps",
                                "adversary", "init", "select_episodes", "select_per_budget"}
    assert set(main_cells[1]) == base | {"cell", "kind", "budget", "threat", "episodes", "seed", "adversary",
                                         "attacks", "cascade_below"}


@pytest.mark.parametrize("threat, match", [
    ("attacks/faults.yaml", "kind tracks run pr-mdp and nr-mdp"),
    ("attacks/coupled.yaml", "kind tracks run pr-mdp and nr-mdp"),
])
def test_a_kind_without_a_track_is_one_line(tiny_models, tmp_path, capsys, threat, match) -> None:
    from robust_rl.cli import main

    code = main(["leaderboard", "submit", str(tiny_models("ppo", ENV)), "--env", ENV, "--algo", "ppo", "--name", "x",
                 "--threat", threat, "--quick", "--out", str(tmp_path / "board"), "--work-dir", str(tmp_path / "w")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and match in err[0]
    assert not (tmp_path / "board").exists()


def test_an_alpha_of_zero_or_an_old_protocol_is_refused(tiny_models, tmp_path) -> None:
    from robust_rl.attacks.threat import load_threat
    from robust_rl.leaderboard.submit import submit

    zero = tmp_path / "zero.yaml"
    zero.write_text("name: zero\nkind: pr-mdp\nbudgets: {Hopper-v5: [0.0, 0.1]}\nsuite: {random: {}}\n")
    common = {"env_id": ENV, "algo": "ppo", "name": "x", "quick": True, "out": tmp_path / "b", "work_dir": tmp_path}
    with pytest.raises(UserError, match=r"alpha 0 in the Hopper-v5 grid.*\(0, 1\]"):
        submit(tiny_models("ppo", ENV), threat=load_threat(zero), **common)
    with pytest.raises(UserError, match="kind tracks start at protocol 4"):
        submit(tiny_models("ppo", ENV), threat="attacks/pr-mdp.yaml", protocol_version="3", **common)


def test_the_cross_threat_table_shows_both_tracks_and_a_dash_where_one_is_missing(submitted, tmp_path) -> None:
    from robust_rl.leaderboard.cross_threat import cross_threat_tables
    from robust_rl.leaderboard.site import build_site

    root = tmp_path / "board"
    kind = {**submitted["entry"], "name": "both"}
    both = protocol_entry("both", env_id=ENV, quick=True, clean_returns=[3000.0, 3100.0, 3200.0],
                          cells=[{"budget": b, "attacks": {"mas": [900.0 - 100 * i + k for k in range(3)]}}
                                 for i, b in enumerate([0.05, 0.1, 0.25, 0.5])])
    alone = protocol_entry("alone", env_id=ENV, quick=True, clean_returns=[3000.0, 3100.0, 3200.0],
                           cells=[{"budget": b, "attacks": {"mas": [2000.0 - 300 * i + k for k in range(3)]}}
                                  for i, b in enumerate([0.05, 0.1, 0.25, 0.5])])
    for e in (both, alone, kind):
        write_entry(e, root)
    tables = cross_threat_tables([both, alone, kind])
    assert [t["env"] for t in tables] == [ENV]
    assert [t["track"] for t in tables[0]["tracks"]] == [f"{ENV}__action-l2l2-h5", TRACK]
    rows = {r["name"]: r for r in tables[0]["rows"]}
    assert set(rows) == {"both", "alone"}
    main_cell, kind_cell = rows["both"]["cells"]
    assert main_cell["auc_text"] == f"{both['robust_auc']['mean']:.3f}"
    assert kind_cell["auc_text"] == f"{kind['robust_auc']['mean']:.3f}"
    assert main_cell["success_text"] == f"{both['survival']['success_rate'][2]:.2f} at B=0.25"  # middle of 4
    assert kind_cell["success_text"] == f"{kind['survival']['success_rate'][2]:.2f} at α=0.02"  # middle of 5
    assert rows["alone"]["cells"][1] == {**rows["alone"]["cells"][1], "present": False, "auc_text": "–",
                                         "success_text": "–"}
    assert rows["alone"]["cells"][0]["present"]
    build_site(root, tmp_path / "site")
    page = (tmp_path / "site" / "cross-threat.html").read_text()
    row = page.split(f'data-agent="{ENV}/alone"')[1].split("</tr>")[0]
    assert row.count("–") == 2 and f"{alone['robust_auc']['mean']:.3f}" in row
    row = page.split(f'data-agent="{ENV}/both"')[1].split("</tr>")[0]
    assert f"{both['robust_auc']['mean']:.3f}" in row and f"{kind['robust_auc']['mean']:.3f}" in row
    assert 'href="cross-threat.html"' in (tmp_path / "site" / "index.html").read_text()
    track_page = (tmp_path / "site" / "tracks" / f"{TRACK}.html").read_text()
    assert "worst α=0.005" in track_page and "success α=0.005" in track_page


def test_committed_entries_validate_unchanged_under_the_extended_schema() -> None:
    paths = sorted(BOARD.glob("*/*.json"))
    assert paths
    for path in paths:
        text = path.read_text()
        entry = validate_entry(json.loads(text), where=str(path))
        assert json.dumps(entry, indent=1) + "\n" == text
        check_entry_consistency(entry, where=str(path))


def test_compare_writes_alpha_on_a_kind_track_and_b_on_a_delta_track(submitted) -> None:
    """`leaderboard compare` of two kind entries names the grid values α, and equal entries compare as equal."""
    from robust_rl.leaderboard.compare import compare_entries_pair, format_comparison

    e = submitted["entry"]
    c = compare_entries_pair(e, e)
    text = format_comparison(c)
    grid = [b["budget"] for b in e["budgets"]]
    assert c["symbol"] == "α" and all(f"| worst α={b:g} |" in text for b in grid) and "worst B=" not in text
    assert c["auc"]["diff_ci95"] == [0.0, 0.0]
    delta = {**e, "threat_model": {k: v for k, v in e["threat_model"].items() if k != "kind"}}
    assert format_comparison(compare_entries_pair(delta, delta)).count("| worst B=") == len(grid)
