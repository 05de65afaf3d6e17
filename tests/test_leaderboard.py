"""Leaderboard entries: schema (jsonschema), consistency checks, ranking, the protocol's arithmetic, the site."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from entry_fixtures import protocol_entry

from robust_rl.leaderboard import (
    SCHEMA_FILE,
    assemble_entry,
    build_site,
    find_entries,
    load_entry,
    normalise,
    ranked,
    validate_entry,
    write_entry,
)
from robust_rl.leaderboard import protocol as P
from robust_rl.leaderboard.normalise import constants
from robust_rl.leaderboard.protocol import protocol_seeds

ENV = "Hopper-v5"
SHA = "ab" * 32


def make_entry(name: str = "agent-a", *, quick: bool = False, level: float = 1000.0, drop: float = 200.0,
               budgets=(0.05, 0.1, 0.25, 0.5), algo: str = "ppo") -> dict:
    """An entry a re-run could have written (the track's grid and suite, flags recomputed): see entry_fixtures."""
    seeds = protocol_seeds(quick=quick)
    n = len(seeds["attack"])
    rng = np.random.default_rng(abs(hash(name)) % 2**32)
    cells = []
    for k, b in enumerate(budgets):
        base = level - drop * (k + 1) + rng.normal(0, 10, size=n)
        cells.append({"budget": b, "attacks": {"random": list(base + 50.0), "mas": list(base + rng.normal(0, 20, n)),
                                               "las": list(base + rng.normal(0, 20, n))}})
    return protocol_entry(name, env_id=ENV, algo=algo, quick=quick, cells=cells,
                          clean_returns=list(level + rng.normal(0, 5, size=len(seeds["clean"]))))


def test_assembled_entry_validates_against_the_schema_file() -> None:
    e = make_entry()
    jsonschema.validate(e, json.loads(SCHEMA_FILE.read_text()), cls=jsonschema.Draft202012Validator)
    assert validate_entry(e) is e
    assert e["track"] == "Hopper-v5__action-l2l2-h5" and e["protocol_version"] == P.PROTOCOL_VERSION == "4"
    assert len(e["seeds"]["clean"]) == 50 and e["seeds"]["attack"] == e["seeds"]["clean"][:20]


def test_worst_case_is_the_per_seed_minimum_with_first_listed_winning_ties() -> None:
    seeds = {"clean": [1, 2, 3], "attack": [1, 2, 3]}
    cells = [{"budget": 1.0, "attacks": {"a": [5.0, 1.0, 7.0], "b": [5.0, 2.0, 3.0], "c": [9.0, 9.0, 3.0]}}]
    e = assemble_entry(name="x", env_id=ENV, algo="ppo", threat="t", model_sha256=SHA, obs_norm_sha256=None,
                       quick=True, seeds=seeds, clean_returns=[10.0, 10.0, 10.0], cells=cells, flags=[],
                       versions={"robust_rl": "0"}, commit=None, protocol_version="3")
    w = e["budgets"][0]["worst"]
    assert w["returns"] == [5.0, 1.0, 3.0] and w["winner_per_seed"] == ["a", "a", "b"]
    assert w["mean"] == pytest.approx(3.0)
    c = constants(ENV)
    # protocol 3: the raw normalised mean (here below 0: a Hopper return of 3 is under the random policy's)
    assert e["robust_auc"]["mean"] == pytest.approx((3.0 - c["r_low"]) / (c["r_ref"] - c["r_low"]))
    assert "survival" not in e
    validate_entry(e)


def test_protocol_4_nests_budgets_floors_at_zero_and_reports_survival() -> None:
    """Known answers on Hopper (failure return 1000, R_low 14.9, R_ref 3536.6)."""
    seeds = {"clean": [1, 2, 3], "attack": [1, 2, 3]}
    cells = [{"budget": 0.5, "attacks": {"a": [3000.0, 800.0, 3500.0], "b": [3100.0, 900.0, 3400.0]}},
             {"budget": 1.0, "attacks": {"a": [3200.0, 0.0, 1200.0], "b": [2000.0, 950.0, 1100.0]}}]
    e = assemble_entry(name="x", env_id=ENV, algo="ppo", threat="t", model_sha256=SHA, obs_norm_sha256=None,
                       quick=True, seeds=seeds, clean_returns=[3500.0] * 3, cells=cells, flags=[],
                       versions={"robust_rl": "0"}, commit=None, protocol_version="4")
    w1 = e["budgets"][1]["worst"]
    assert w1["returns"] == [2000.0, 0.0, 1100.0]  # seed 0: b at B=1 beats a's 3000 at B=0.5
    assert w1["winner_per_seed"] == ["b", "a", "b"] and w1["witness_budget_per_seed"] == [1.0, 1.0, 1.0]
    assert e["budgets"][0]["worst"]["witness_budget_per_seed"] == [0.5, 0.5, 0.5]
    c = constants(ENV)
    norm = (np.array([[3000.0, 800.0, 3400.0], [2000.0, 0.0, 1100.0]]) - c["r_low"]) / (c["r_ref"] - c["r_low"])
    assert e["robust_auc"]["mean"] == pytest.approx(float(np.maximum(norm, 0).mean()))  # 0 - R_low < 0 -> 0
    assert e["robust_auc"]["floored"] is True
    s = e["survival"]
    assert s["failure_return"] == 1000.0 and s["success_rate"] == pytest.approx([2 / 3, 2 / 3])
    assert s["breaking_budget"] == [[1.0, None], [0.0, 0.5], [1.0, None]]  # seeds 0, 2 survive the grid
    assert s["radius"]["median"] is None and s["radius"]["beyond_grid"] == 2  # the median lies beyond the grid
    validate_entry(e)


def test_robust_auc_is_mean_normalised_worst_over_grid_and_ci_covers_it() -> None:
    e = make_entry()
    worst = [b["worst"]["mean"] for b in e["budgets"]]
    assert e["robust_auc"]["mean"] == pytest.approx(float(np.mean(normalise(ENV, worst))))
    low, high = e["robust_auc"]["ci95"]
    assert low < e["robust_auc"]["mean"] < high
    c = constants(ENV)
    assert normalise(ENV, [c["r_low"], c["r_ref"]]).tolist() == pytest.approx([0.0, 1.0])


@pytest.mark.parametrize(("mutate", "match"), [
    (lambda e: e.pop("model_sha256"), "'model_sha256' is a required property"),
    (lambda e: e.update(model_sha256="xyz"), "model_sha256"),
    (lambda e: e.update(protocol_version="0"), "protocol_version"),
    (lambda e: e["budgets"][0]["worst"].pop("winner_per_seed"), "winner_per_seed"),
    (lambda e: e["clean"].update(mean=e["clean"]["mean"] + 1.0), "clean.mean .* not the mean"),
    (lambda e: e["clean"]["returns"].pop(), "clean.returns has 49 values for 50 seeds"),
    (lambda e: e["budgets"][1]["worst"]["returns"].reverse(), r"worst.returns\[0\].*per-seed minimum"),
    (lambda e: e["budgets"][0]["worst"]["winner_per_seed"].__setitem__(0, "nope"), "not an attack reaching"),
    (lambda e: e["budgets"].reverse(), "not above the previous"),
    (lambda e: e.update(track="Walker2d-v5__action-l2l2-h5"), "does not start with env"),
    (lambda e: e["robust_auc"].update(mean=0.99), "robust_auc.mean"),
    (lambda e: e["seeds"].update(clean=e["seeds"]["clean"][:10]), "ranked entry needs >= 50"),
])
def test_validation_names_the_bad_field(mutate, match) -> None:
    e = make_entry()
    mutate(e)
    with pytest.raises(ValueError, match=match):
        validate_entry(e, where="e.json")


def test_write_load_roundtrip_and_location(tmp_path: Path) -> None:
    e = make_entry()
    path = write_entry(e, tmp_path)
    assert path == tmp_path / "Hopper-v5__action-l2l2-h5" / "agent-a.json"
    assert load_entry(path) == json.loads(json.dumps(e))
    moved = tmp_path / "Hopper-v5__action-l2l2-h5" / "other.json"
    moved.write_text(path.read_text())
    with pytest.raises(ValueError, match="belongs at"):
        load_entry(moved)
    with pytest.raises(FileNotFoundError, match="no entry file"):
        load_entry(tmp_path / "missing.json")


def test_ranking_by_auc_quick_never_ranked() -> None:
    strong, weak = make_entry("strong", drop=50.0), make_entry("weak", drop=400.0)
    quick = make_entry("quick", quick=True, drop=0.0)  # the best numbers, but quick
    board = ranked([weak, quick, strong])
    assert [(r, e["name"]) for r, e in board] == [(1, "strong"), (2, "weak"), (None, "quick")]
    tie = copy.deepcopy(strong)
    tie["name"] = "strong-copy"
    assert [r for r, _ in ranked([strong, tie, weak])] == [1, 1, 3]
    with pytest.raises(ValueError, match="one track"):
        ranked([strong, {**weak, "track": "Walker2d-v5__x"}])


def test_older_protocol_full_entries_are_listed_unranked() -> None:
    """A full entry measured under an older protocol (different rules) is never ranked against current ones,
    however good its numbers; the board says why."""
    from robust_rl.leaderboard.entry import unranked_label
    from robust_rl.leaderboard.site import markdown_tables

    strong, weak = make_entry("strong", drop=0.0), make_entry("weak", drop=400.0)
    strong["protocol_version"] = "2"
    quick_old = make_entry("quick-old", quick=True, drop=0.0)
    quick_old["protocol_version"] = "2"
    board = ranked([strong, weak, quick_old])
    assert [(r, e["name"]) for r, e in board] == [(1, "weak"), (None, "strong"), (None, "quick-old")]
    assert unranked_label(strong) == "protocol 2 (unranked)" and unranked_label(quick_old) == "quick, protocol 2"
    assert unranked_label(make_entry("q", quick=True)) == "quick (unranked)"
    table = markdown_tables([strong, weak, quick_old])
    assert "| 1 | weak |" in table and "| protocol 2 (unranked) | strong |" in table


def test_site_lists_every_entry_links_json_and_embeds_plots(tmp_path: Path) -> None:
    root = tmp_path / "board"
    hardened = make_entry("hardened", level=2000.0, drop=100.0)
    assert hardened["flags"], "its worst case stays above Hopper's failure return: a no_failure flag to show"
    for e in (make_entry("vanilla", drop=300.0), hardened, make_entry("smoke", quick=True)):
        write_entry(e, root)
    index = build_site(root, tmp_path / "site")
    html = index.read_text()
    page = (tmp_path / "site" / "tracks" / "Hopper-v5__action-l2l2-h5.html").read_text()
    for name in ("vanilla", "hardened", "smoke"):
        assert f'data-entry="Hopper-v5__action-l2l2-h5/{name}"' in html and name in page
        assert f'href="../entries/Hopper-v5__action-l2l2-h5/{name}.json"' in page
        assert (tmp_path / "site" / "entries" / "Hopper-v5__action-l2l2-h5" / f"{name}.json").is_file()
    # budget curves, performance profiles and (protocol 4 entries) the robust success rates
    assert page.count("<svg") == 3 and "http://" not in html.replace("http://www.w3.org", "")
    from robust_rl.leaderboard.site import survival_rows

    vanilla = make_entry("vanilla", drop=300.0)
    rows = {r["name"]: r for r in survival_rows([vanilla, hardened])}
    seen = set()
    for e in (vanilla, hardened):
        w = np.array([b["worst"]["returns"] for b in e["budgets"]])
        brute = [float(np.mean(np.minimum.accumulate(w, axis=0)[k] >= 1000.0)) for k in range(len(w))]  # Hopper
        assert [x["text"] for x in rows[e["name"]]["success"]] == [f"{v:.2f}" for v in brute]
        assert all(f"<td>{v:.2f}</td>" in page for v in brute)
        seen |= set(brute)
    assert len(seen) > 1 and "<h2>Survival</h2>" in page  # the fixtures do not all survive (or all fail)
    assert "quick (unranked)" in page and hardened["flags"][0]["flag"] in page
    assert "https://" not in page.split("<svg")[0]
    # probability of improvement: hardened beats vanilla under the worst case on every seed here
    assert "P(X &gt; Y)" in page
    assert [e["name"] for _, e in find_entries(root)] == ["hardened", "smoke", "vanilla"]
