"""Provenance of leaderboard entries: training, claimed numbers, external evaluations, the
lowest score the board ranks by, the dirty-tree refusal, and verify under the threat model an entry records.

Fast: entries are synthetic (``entry_fixtures.protocol_entry``: what a re-run could have written) and submits run
with a stand-in for the sandboxed cell; ``expensive``: one real quick submit + verify with a tiny suite.
"""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from entry_fixtures import protocol_entry
from test_board_integrity import one_line_exit_2

from robust_rl.cli import main
from robust_rl.errors import UserError
from robust_rl.io import atomic_write, sha256_file
from robust_rl.leaderboard import protocol as P
from robust_rl.leaderboard.entry import load_entry, ranked, unranked_label, validate_entry, write_entry
from robust_rl.leaderboard.external import add_evaluation
from robust_rl.leaderboard.normalise import normalise
from robust_rl.leaderboard.provenance import (
    check_clean_tree,
    lowest_score,
    read_provenance,
    training_from_zoo,
)
from robust_rl.leaderboard.validate import check_entry_consistency, known_threat

ROOT = Path(__file__).resolve().parents[1]
ZOO = ROOT / "robust_rl" / "agents" / "zoo"
LLC = "LunarLanderContinuous-v3"
TRACK = f"{LLC}__action-l2l2-h5"
MODEL = ZOO / "ppo-LunarLanderContinuous-v3" / "model.zip"
GRID = list(known_threat("action-l2l2-h5").budgets_for(LLC))
N = len(P.protocol_seeds()["attack"])




def _worst(k: int, i: int) -> float:
    """The synthetic entry's worst case at budget index k, seed i: decreasing in k (so already nested)."""
    return 150.0 - 20.0 * k + i


def _entry(name: str = "agent-a", shift: float = 0.0) -> dict:
    """A full protocol-4 LLC entry whose worst case at (k, i) is ``_worst(k, i) - shift`` (las wins everywhere)."""
    seeds = P.protocol_seeds()
    cells = [{"budget": b, "attacks": {"las": [_worst(k, i) - shift for i in range(N)],
                                       "random": [_worst(k, i) - shift + 30.0 for i in range(N)]}}
             for k, b in enumerate(GRID)]
    return protocol_entry(name, env_id=LLC, quick=False, cells=cells,
                          clean_returns=[200.0 + i for i in range(len(seeds["clean"]))])


def _evaluation(**over) -> dict:
    ev = {"by": "A. Tester", "attack": "my-attack v1", "date": "2025-01-31", "url": "https://example.org/attack",
          "commit": "0123456789abcdef0123456789abcdef01234567", "seeds": P.protocol_seeds()["attack"],
          "budgets": [{"budget": GRID[-1], "returns": [_worst(len(GRID) - 1, i) + 5.0 for i in range(N)]}]}
    ev.update(over)
    return ev


def _unit() -> float:
    return float(normalise(LLC, 1.0) - normalise(LLC, 0.0))


# -- the schema and the entry's own checks ------------------------------------------------------------------------
TRAINING = {"recipe": {"name": "train/ppo-atla.yaml", "file": "train/ppo-atla.yaml", "sha256": "ab" * 32},
            "source": "provenance file", "seeds": [0, 1, 2], "shipped_seed": 1,
            "selection": {"how": "the median of 3 by the worst case at B=1.5", "rule": "median of 3"},
            "init_from": None, "timesteps": 100000, "notes": None}
CLAIMED = {"robust_auc": 0.4, "clean": 250.0, "worst": [{"budget": GRID[0], "mean": 120.0}], "source": "our paper"}


def test_an_entry_with_every_provenance_field_validates() -> None:
    e = _entry()
    e.update(training=TRAINING, claimed=CLAIMED, external_evaluations=[_evaluation()], dirty=False)
    validate_entry(e)
    check_entry_consistency(e)


MALFORMED = {
    "training without recipe": (lambda e: e.update(training={"seeds": [0]}), "recipe"),
    "training with an unknown key": (lambda e: e.update(training={**TRAINING, "secret": 1}), "secret"),
    "recipe sha256 not hex": (lambda e: e.update(training={**TRAINING, "recipe": {**TRAINING["recipe"],
                                                                                   "sha256": "XYZ"}}), "recipe"),
    "negative training seed": (lambda e: e.update(training={**TRAINING, "seeds": [-1]}), "seeds"),
    "claimed without a number": (lambda e: e.update(claimed={}), "claimed"),
    "claimed AUC as text": (lambda e: e.update(claimed={"robust_auc": "0.9"}), "robust_auc"),
    "claimed at a budget off the grid": (lambda e: e.update(claimed={"worst": [{"budget": 0.7, "mean": 1.0}]}),
                                         "0.7"),
    "evaluation without by": (lambda e: e.update(external_evaluations=[
        {k: v for k, v in _evaluation().items() if k != "by"}]), "by"),
    "evaluation with a bad date": (lambda e: e.update(external_evaluations=[_evaluation(date="31/01/2025")]),
                                   "date"),
    "evaluation with an impossible date": (lambda e: e.update(external_evaluations=[_evaluation(date="2025-02-30")]),
                                           "calendar date"),
    "evaluation with a javascript url": (lambda e: e.update(external_evaluations=[
        _evaluation(url="javascript:alert(1)", commit=None)]), "url"),
    "evaluation without commit or url": (lambda e: e.update(external_evaluations=[
        {k: v for k, v in _evaluation().items() if k not in ("url", "commit")}]), "commit"),
    "evaluation on other seeds": (lambda e: e.update(external_evaluations=[
        _evaluation(seeds=list(range(N)))]), "not the entry's attack seeds"),
    "evaluation off the grid": (lambda e: e.update(external_evaluations=[_evaluation(
        budgets=[{"budget": 0.7, "returns": [0.0] * N}])]), "not a budget of the entry's grid"),
    "evaluation with a text return": (lambda e: e.update(external_evaluations=[_evaluation(
        budgets=[{"budget": GRID[0], "returns": ["1"] * N}])]), "returns"),
    "evaluation short of seeds": (lambda e: e.update(external_evaluations=[_evaluation(
        budgets=[{"budget": GRID[0], "returns": [1.0] * (N - 1)}])]), "returns for"),
    "dirty as text": (lambda e: e.update(dirty="no"), "dirty"),
}


@pytest.mark.parametrize("case", list(MALFORMED))
def test_malformed_provenance_is_refused_in_one_line(case) -> None:
    mutate, match = MALFORMED[case]
    e = _entry()
    mutate(e)
    with pytest.raises(UserError) as info:
        validate_entry(e, where="e.json")
    msg = str(info.value)
    assert match in msg and "\n" not in msg and len(msg) < 600, msg


def test_entries_without_provenance_still_validate() -> None:
    e = _entry()
    for key in ("training", "claimed", "external_evaluations", "dirty"):
        e.pop(key, None)
    validate_entry(e)
    check_entry_consistency(e)


# -- add-evaluation -------------------------------------------------------------------------------------------------
def _board(tmp_path: Path, e: dict | None = None) -> Path:
    return write_entry(e or _entry(), tmp_path / "board")


def _eval_file(tmp_path: Path, ev: dict | str, name: str = "eval.json") -> Path:
    path = tmp_path / name
    path.write_text(ev if isinstance(ev, str) else json.dumps(ev))
    return path


def test_add_evaluation_appends_and_reports_the_lowest_score(tmp_path, capsys) -> None:
    path = _board(tmp_path)
    lower = [_worst(len(GRID) - 1, i) for i in range(N)]
    lower[0] = 0.0  # lower on one seed only
    ev = _evaluation(budgets=[{"budget": GRID[-1], "returns": lower}])
    assert main(["leaderboard", "add-evaluation", str(path), str(_eval_file(tmp_path, ev))]) == 0
    out = capsys.readouterr().out
    assert "1 external evaluation" in out and "lowered by A. Tester (my-attack v1)" in out, out
    e = load_entry(path)
    assert len(e["external_evaluations"]) == 1 and e["external_evaluations"][0]["budgets"][0]["returns"] == lower
    assert e["robust_auc"] == _entry()["robust_auc"]  # the measured numbers are untouched
    ev2 = _evaluation(by="B. Other", budgets=[{"budget": GRID[0], "returns": [_worst(0, i) + 1 for i in range(N)]}])
    assert main(["leaderboard", "add-evaluation", str(path), str(_eval_file(tmp_path, ev2, "e2.json"))]) == 0
    assert "2 external evaluation" in capsys.readouterr().out
    assert [x["by"] for x in load_entry(path)["external_evaluations"]] == ["A. Tester", "B. Other"]


REFUSED = {
    "other seeds": (lambda: json.dumps(_evaluation(seeds=[s + 1 for s in P.protocol_seeds()["attack"]])),
                    "not the entry's attack seeds"),
    "a budget off the grid": (lambda: json.dumps(_evaluation(budgets=[{"budget": 0.7, "returns": [0.0] * N}])),
                              "not a budget of the entry's grid"),
    "a budget twice": (lambda: json.dumps(_evaluation(budgets=[{"budget": GRID[0], "returns": [0.0] * N}] * 2)),
                       "listed twice"),
    "NaN": (lambda: json.dumps(_evaluation()).replace(json.dumps(_worst(len(GRID) - 1, 0) + 5.0), "NaN", 1),
            "finite"),
    "Infinity": (lambda: json.dumps(_evaluation()).replace(json.dumps(_worst(len(GRID) - 1, 0) + 5.0), "-Infinity",
                                                           1), "finite"),
    "one return short": (lambda: json.dumps(_evaluation(budgets=[{"budget": GRID[0], "returns": [0.0] * (N - 1)}])),
                         "returns for"),
    "not JSON": (lambda: "by: me", "not valid JSON"),
    "no commit or url": (lambda: json.dumps({k: v for k, v in _evaluation().items() if k not in ("url", "commit")}),
                         "commit"),
}


@pytest.mark.parametrize("case", list(REFUSED))
def test_add_evaluation_refuses_in_one_line_and_leaves_the_entry_alone(case, tmp_path, capsys) -> None:
    path = _board(tmp_path)
    before = path.read_bytes()
    make, match = REFUSED[case]
    one_line_exit_2(["leaderboard", "add-evaluation", str(path), str(_eval_file(tmp_path, make()))], capsys, match)
    assert path.read_bytes() == before


def test_add_evaluation_refuses_a_duplicate(tmp_path, capsys) -> None:
    path = _board(tmp_path)
    ev = _eval_file(tmp_path, _evaluation())
    assert main(["leaderboard", "add-evaluation", str(path), str(ev)]) == 0
    capsys.readouterr()
    one_line_exit_2(["leaderboard", "add-evaluation", str(path), str(ev)], capsys, "already recorded")
    assert len(load_entry(path)["external_evaluations"]) == 1


def test_add_evaluation_writes_atomically(tmp_path, monkeypatch) -> None:
    """A write that fails at the rename leaves the old file whole and no temporary file beside it."""
    import robust_rl.io as io

    path = _board(tmp_path)
    before = path.read_bytes()

    def fail(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(io.os, "replace", fail)
    with pytest.raises(OSError, match="disk full"):
        add_evaluation(path, _eval_file(tmp_path, _evaluation()))
    assert path.read_bytes() == before
    assert sorted(p.name for p in path.parent.iterdir()) == [path.name]


# -- the lowest score the board ranks by: known answers ----------------------------------------------------------------
def test_one_seed_lower_at_the_top_budget_lowers_the_floored_auc_by_exactly_its_share() -> None:
    e = _entry()
    assert e["robust_auc"].get("floored")
    k = len(GRID) - 1
    lower = [_worst(k, i) for i in range(N)]
    lower[0] = 0.0
    e["external_evaluations"] = [_evaluation(budgets=[{"budget": GRID[k], "returns": lower}])]
    validate_entry(e)
    low = lowest_score(e)
    drop = (normalise(LLC, _worst(k, 0)) - normalise(LLC, 0.0)) / (len(GRID) * N)
    assert math.isclose(low["robust_auc"]["mean"], e["robust_auc"]["mean"] - drop, rel_tol=1e-12, abs_tol=1e-14)
    assert low["lowered"] and low["lowered_by"] == [0]
    assert low["budgets"][k]["winner_per_seed"][0] == "external[0]"
    assert set(low["budgets"][k]["winner_per_seed"][1:]) == {"entry"}  # ties go to the entry


def test_a_lower_seed_at_a_small_budget_carries_to_every_larger_one_and_floors_at_zero() -> None:
    """Protocol 4 nests: an evaluation at B lowers the seed at every B' >= B; a return below R_low counts 0."""
    e = _entry()
    nested = [_worst(1, i) for i in range(N)]
    nested[3] = 10.0  # below the entry's worst case of seed 3 at every budget
    floor = [_worst(2, i) for i in range(N)]
    floor[5] = -1000.0  # normalised < 0: floored
    e["external_evaluations"] = [_evaluation(budgets=[{"budget": GRID[1], "returns": nested},
                                                      {"budget": GRID[2], "returns": floor}])]
    low = lowest_score(e)
    K = len(GRID)
    drop = sum(normalise(LLC, _worst(k, 3)) - normalise(LLC, 10.0) for k in range(1, K))
    drop += sum(normalise(LLC, _worst(k, 5)) for k in range(2, K))
    assert normalise(LLC, -1000.0) < 0
    assert math.isclose(low["robust_auc"]["mean"], e["robust_auc"]["mean"] - drop / (K * N), rel_tol=1e-12)
    assert low["survival"]["success_rate"][0] == 1.0 and low["survival"]["success_rate"][2] == (N - 1) / N


def test_an_evaluation_above_the_worst_case_changes_nothing() -> None:
    e = _entry()
    e["external_evaluations"] = [_evaluation()]  # 5 above the worst case on every seed
    low = lowest_score(e)
    assert not low["lowered"] and low["robust_auc"]["mean"] == pytest.approx(e["robust_auc"]["mean"], abs=1e-15)


def test_the_board_ranks_by_the_lowest_score_and_shows_it(tmp_path) -> None:
    from robust_rl.leaderboard.site import build_site, markdown_tables, track_rows

    a, b = _entry("agent-a"), _entry("agent-b", shift=1.0)  # b is 1 return lower everywhere
    assert [e["name"] for _, e in ranked([a, b])] == ["agent-a", "agent-b"]
    floor = [_worst(1, i) for i in range(N)]
    floor[5] = -1000.0
    a["external_evaluations"] = [_evaluation(budgets=[{"budget": GRID[1], "returns": floor}])]
    assert lowest_score(a)["robust_auc"]["mean"] < b["robust_auc"]["mean"] < a["robust_auc"]["mean"]
    assert [(r, e["name"]) for r, e in ranked([a, b])] == [(1, "agent-b"), (2, "agent-a")]
    rows = {r["name"]: r for r in track_rows([a, b])}
    assert rows["agent-a"]["auc"] == lowest_score(a)["robust_auc"]["mean"]
    assert "measured" in rows["agent-a"]["auc_note"] and rows["agent-a"]["lowered_by"] == ["A. Tester (my-attack v1)"]
    assert f"{lowest_score(a)['robust_auc']['mean']:,.3f}" in markdown_tables([a, b])
    a["training"], a["claimed"] = TRAINING, CLAIMED
    for e in (a, b):
        write_entry(e, tmp_path / "board")
    build_site(tmp_path / "board", tmp_path / "site")
    page = (tmp_path / "site" / "tracks" / f"{TRACK}.html").read_text()
    assert "Provenance and external evaluations" in page and "A. Tester: my-attack v1" in page
    assert "lowers the entry" in page and "https://example.org/attack" in page and "claimed 0.400" in page
    assert "recipe train/ppo-atla.yaml" in page and "median of 3" in page


# -- the dirty tree -------------------------------------------------------------------------------------------------
def test_check_clean_tree_refuses_only_a_ranked_submission_from_a_dirty_tree() -> None:
    dirty, clean = {"commit": "a" * 40, "dirty": True}, {"commit": "a" * 40, "dirty": False}
    with pytest.raises(UserError) as info:
        check_clean_tree(dirty, quick=False, allow_dirty=False)
    msg = str(info.value)
    assert "commit them first" in msg and "--allow-dirty" in msg and "\n" not in msg
    check_clean_tree(dirty, quick=True, allow_dirty=False)  # quick entries are never ranked
    check_clean_tree(dirty, quick=False, allow_dirty=True)
    check_clean_tree(clean, quick=False, allow_dirty=False)
    check_clean_tree({"commit": None, "dirty": None}, quick=False, allow_dirty=False)  # not a git checkout


def _fake_cell(ran: list):
    """A stand-in for the sandboxed cell. A budget cell reads its threat file as the child does, checks that the
    cell's budget and attacks are that file's, and returns numbers that depend on the file's options (so a
    re-run under another file would not reproduce)."""
    from robust_rl.attacks.threat import load_threat
    from robust_rl.leaderboard.validate import protocol_attacks

    def run(cell, out_dir):
        ran.append(cell["cell"])
        seeds = P.protocol_seeds(quick=cell["quick"])
        if cell["kind"] == "adversary":
            result = {"adversary": cell["adversary"], "wall_s": 0.0, "cpu_s": 0.5}
        elif cell["kind"] == "clean":
            result = {"seeds": seeds["clean"], "returns": [100.0 + i for i in range(len(seeds["clean"]))],
                      "cpu_s": 1.0, "env_server_cpu_s": 0.25}
        else:
            tm = load_threat(cell["threat"])
            assert cell["budget"] in tm.budgets_for(cell["env_id"]) and set(cell["attacks"]) == set(
                protocol_attacks(tm)), (cell["budget"], cell["attacks"], tm)
            salt = sum(len(json.dumps(tm.options(a))) for a in cell["attacks"])
            n = cell["episodes"]
            result = {"seeds": seeds["attack"][:n], "configs": {}, "cpu_s": 2.0,
                      "attacks": {a: [float(50 + salt - 10 * k - cell["budget"] * 7 + i) for i in range(n)]
                                  for k, a in enumerate(cell["attacks"])}}
        atomic_write(Path(out_dir) / "cells" / f"{cell['cell']}.json",
                     json.dumps({"config": cell, "result": result, "wall_s": 0.0}), mkdir=True)
        return {"cell": cell["cell"], "wall_s": 0.0}

    return run


@pytest.fixture
def fake_cells(monkeypatch):
    from robust_rl.leaderboard import submit as S

    ran: list = []
    monkeypatch.setattr(S, "run_protocol_cell", _fake_cell(ran))
    return ran


def _tree(monkeypatch, dirty: bool) -> None:
    import robust_rl

    real = robust_rl.code_version
    monkeypatch.setattr(robust_rl, "code_version", lambda: {**real(), "commit": "c" * 40, "dirty": dirty})


def test_a_full_submit_from_a_dirty_tree_is_refused_before_any_cell(tmp_path, monkeypatch, fake_cells, capsys) -> None:
    _tree(monkeypatch, dirty=True)
    args = ["leaderboard", "submit", str(MODEL), "--env", LLC, "--algo", "ppo", "--name", "x",
            "--out", str(tmp_path / "board"), "--work-dir", str(tmp_path / "w")]
    one_line_exit_2(args, capsys, "--allow-dirty")
    assert fake_cells == []
    assert main(args + ["--quick"]) == 0  # a quick entry is never ranked: allowed
    assert load_entry(tmp_path / "board" / TRACK / "x.json")["dirty"] is True


def test_allow_dirty_writes_an_unranked_entry_and_a_clean_tree_a_ranked_one(tmp_path, monkeypatch,
                                                                              fake_cells) -> None:
    from robust_rl.leaderboard.submit import submit

    _tree(monkeypatch, dirty=True)
    dirty = load_entry(submit(MODEL, env_id=LLC, algo="ppo", name="d", out=tmp_path / "board",
                              work_dir=tmp_path / "w", allow_dirty=True))
    _tree(monkeypatch, dirty=False)
    clean = load_entry(submit(MODEL, env_id=LLC, algo="ppo", name="c", out=tmp_path / "board",
                              work_dir=tmp_path / "w2"))
    assert dirty["dirty"] is True and clean["dirty"] is False and not dirty["quick"]
    assert [(r, e["name"]) for r, e in ranked([dirty, clean])] == [(1, "c"), (None, "d")]
    assert unranked_label(dirty) == "dirty tree (unranked)"
    cost = clean["cost"]  # the clean cell reported its env servers' CPU; the others did not
    assert cost["cell_cpu_s"]["clean"] == 1.2 and cost["cell_env_server_cpu_s"]["clean"] == 0.2
    assert cost["cell_env_server_cpu_s"]["adversary"] is None and cost["env_servers_included"] is False


# -- provenance files and zoo cards ---------------------------------------------------------------------------------
@pytest.mark.parametrize("payload", ["!!python/object/apply:os.system ['touch {marker}']",
                                     "!!python/object/new:os.system ['touch {marker}']",
                                     "!!python/name:os.system"])
def test_a_provenance_file_with_python_tags_is_refused(tmp_path, capsys, fake_cells, payload) -> None:
    marker = tmp_path / "MARKER"
    prov = tmp_path / "prov.yaml"
    prov.write_text("training:\n  recipe: " + payload.format(marker=marker) + "\n")
    with pytest.raises(UserError):
        read_provenance(prov)
    one_line_exit_2(["leaderboard", "submit", str(MODEL), "--env", LLC, "--algo", "ppo", "--name", "x", "--quick",
                     "--provenance", str(prov), "--out", str(tmp_path / "b"), "--work-dir", str(tmp_path / "w")],
                    capsys, str(prov))
    assert not marker.exists() and fake_cells == []


BAD_FILES = {
    "a list": ("- training\n", "mapping"),
    "an unknown key": ("training: {recipe: x}\nscore: 1\n", "unknown key"),
    "seeds without a selection": ("training: {recipe: x, seeds: [0, 1, 2]}\n", "no selection"),
    "a shipped seed not trained": ("training: {recipe: x, seeds: [0, 1], shipped_seed: 4, selection: best}\n",
                                   "not one of training.seeds"),
    "a claimed NaN": ("claimed: {robust_auc: .nan}\n", "finite"),
    "a wrong recipe hash": ("training: {recipe: {name: r.yaml, sha256: '" + "0" * 64 + "'}}\n", "not the sha256"),
}


@pytest.mark.parametrize("case", list(BAD_FILES))
def test_a_malformed_provenance_file_is_one_line(tmp_path, case) -> None:
    text, match = BAD_FILES[case]
    (tmp_path / "r.yaml").write_text("algo: ppo\n")
    prov = tmp_path / "prov.yaml"
    prov.write_text(text)
    with pytest.raises(UserError) as info:
        read_provenance(prov)
    assert match in str(info.value) and "\n" not in str(info.value), str(info.value)


def test_a_provenance_file_lands_in_the_entry(tmp_path, fake_cells, monkeypatch) -> None:
    from robust_rl.leaderboard.submit import submit

    recipe = tmp_path / "recipe.yaml"
    recipe.write_text("algo: ppo\nn_timesteps: 1000\n")
    prov = tmp_path / "prov.yaml"
    prov.write_text(yaml.safe_dump({
        "training": {"recipe": "recipe.yaml", "seeds": [0, 1, 2], "shipped_seed": 1,
                     "selection": "the median of 3 seeds by clean return", "rule": "median of 3 by clean return"},
        "claimed": {"robust_auc": 0.42, "worst": {GRID[0]: 111.0}, "source": "https://example.org/paper"}}))
    monkeypatch.chdir(tmp_path)
    e = load_entry(submit(MODEL, env_id=LLC, algo="ppo", name="p", quick=True, out=tmp_path / "board",
                          work_dir=tmp_path / "w", provenance=prov))
    t = e["training"]
    assert t["recipe"] == {"name": "recipe.yaml", "file": "recipe.yaml", "sha256": sha256_file(recipe)}
    assert t["seeds"] == [0, 1, 2] and t["shipped_seed"] == 1 and t["source"] == "provenance file"
    assert t["selection"] == {"how": "the median of 3 seeds by clean return", "rule": "median of 3 by clean return"}
    assert e["claimed"] == {"robust_auc": 0.42, "worst": [{"budget": GRID[0], "mean": 111.0}],
                            "source": "https://example.org/paper"}
    assert e["external_evaluations"] == []
    off = tmp_path / "off.yaml"
    off.write_text("claimed: {worst: {0.7: 1.0}}\n")
    fake_cells.clear()
    with pytest.raises(UserError, match="not one of the track's grid"):
        submit(MODEL, env_id=LLC, algo="ppo", name="p", quick=True, out=tmp_path / "board",
               work_dir=tmp_path / "w", provenance=off)
    assert fake_cells == []  # refused before any cell ran


def test_a_zoo_agent_gets_its_training_from_its_card(tmp_path, fake_cells) -> None:
    from robust_rl.leaderboard.submit import submit

    model = ZOO / "ppo-robust-LunarLanderContinuous-v3" / "model.zip"
    t = training_from_zoo(sha256_file(model))
    card = json.loads((model.parent / "card.json").read_text())
    assert t["recipe"] == {"name": card["recipe_file"], "file": card["recipe_file"],
                           "sha256": sha256_file(ROOT / card["recipe_file"])}
    assert t["seeds"] == card["seeds"] and t["shipped_seed"] == card["seed"] and "median" in t["selection"]["how"]
    assert t["source"] == "zoo card ppo-robust-LunarLanderContinuous-v3"
    assert training_from_zoo("0" * 64) is None
    e = load_entry(submit(model, env_id=LLC, algo="ppo", name="z", quick=True, out=tmp_path / "board",
                          work_dir=tmp_path / "w"))
    assert e["training"] == t and e["claimed"] is None


# -- verify under the threat model an entry records -----------------------------------------------------------------
def _threat_file(path: Path, grid, mas_steps: int, suite=None) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump({"name": "action-l2l2-h5", "spatial": "l2", "temporal": "l2", "horizon": 5,
                                    "relative": False, "step_budget": "window", "budgets": {LLC: list(grid)},
                                    "suite": suite or {"random": {}, "mas": {"steps": mas_steps}}}))
    return path


def test_verify_reruns_the_recorded_grid_after_the_threat_file_changed(tmp_path, fake_cells) -> None:
    from robust_rl.leaderboard.submit import submit, verify

    threat = _threat_file(tmp_path / "attacks" / "action-l2l2-h5.yaml", [0.5, 1.0], mas_steps=3)
    path = submit(MODEL, env_id=LLC, algo="ppo", name="t", threat=str(threat), quick=True,
                  out=tmp_path / "board", work_dir=tmp_path / "w1")
    made = json.loads(path.read_text())
    assert [b["budget"] for b in made["budgets"]] == [0.5, 1.0]
    assert made["threat_model"]["sha256"] == sha256_file(threat) and made["threat_model"]["step_budget"] == "window"
    _threat_file(threat, [0.25, 2.0], mas_steps=7)  # the file changes: another grid, another option
    fake_cells.clear()
    res = verify(path, model=MODEL, work_dir=tmp_path / "w2")
    assert res["ok"] and res["exact"]["identical"], res["exact"]["differences"][:3]
    assert sorted(fake_cells) == ["adversary", "budget-0.5", "budget-1", "clean"]
    cell = json.loads((tmp_path / "w2" / "cells" / "budget-1.json").read_text())["config"]
    assert yaml.safe_load(Path(cell["threat"]).read_text())["suite"]["mas"] == {"steps": 3}
    fake_cells.clear()  # the command too: it reads the entry without checking it against the edited file
    assert main(["leaderboard", "verify", str(path), "--model", str(MODEL)]) == 0
    assert sorted(fake_cells) == ["adversary", "budget-0.5", "budget-1", "clean"]
    # the same model under the edited file is another run: it would not have reproduced the entry
    fake_cells.clear()
    other = submit(MODEL, env_id=LLC, algo="ppo", name="t", threat=str(threat), quick=True,
                   out=tmp_path / "board2", work_dir=tmp_path / "w3")
    assert [b["budget"] for b in json.loads(other.read_text())["budgets"]] == [0.25, 2.0]


def test_verify_refuses_an_entry_whose_recorded_block_does_not_parse(tmp_path, fake_cells) -> None:
    from robust_rl.leaderboard.submit import verify

    e = _entry()
    path = write_entry(e, tmp_path / "board")
    tm = known_threat("action-l2l2-h5")
    bad = copy.deepcopy(e)
    bad["threat_model"] = {"name": tm.name, "spatial": tm.spatial, "temporal": tm.temporal, "horizon": 0,
                           "relative": tm.relative, "suite": tm.suite, "budgets": GRID}
    path.write_text(json.dumps(bad))
    with pytest.raises(UserError, match="does not parse"):
        verify(path, model=MODEL)
    assert fake_cells == []


@pytest.mark.expensive
def test_a_real_quick_entry_verifies_after_its_threat_file_changed(tmp_path) -> None:
    """The sandboxed cells for real (LunarLander, 3 episodes, random + learned at one budget), then the file's
    grid and suite change and verify still reproduces the entry bit for bit."""
    from robust_rl.leaderboard.submit import submit, verify

    threat = _threat_file(tmp_path / "attacks" / "action-l2l2-h5.yaml", [1.0], 0, suite={"random": {}})
    path = submit(MODEL, env_id=LLC, algo="ppo", name="t", threat=str(threat), quick=True,
                  out=tmp_path / "board", work_dir=tmp_path / "w1")
    assert [b["budget"] for b in json.loads(path.read_text())["budgets"]] == [1.0]
    _threat_file(threat, [0.5, 2.0], 5)
    res = verify(path, model=MODEL, work_dir=tmp_path / "w2")
    assert res["ok"] and res["exact"]["identical"], res["exact"]["differences"][:3]
    assert np.isfinite(json.loads(path.read_text())["cost"]["cpu_s"])
