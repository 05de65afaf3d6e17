"""Worst case over a suite: per-seed minimum of the component results, winners, JSON schema, reproducible."""

import json

import numpy as np
import pytest

from robust_rl.agents import load_agent
from robust_rl.attacks import RandomAttack
from robust_rl.attacks.universal import UniversalAttack
from robust_rl.eval import WorstCaseResult, evaluate, evaluate_worst_case


@pytest.fixture(scope="module")
def hopper(tiny_models):
    return load_agent(tiny_models("ppo", "Hopper-v5"))


def _suite():
    return {"none": None, "random": RandomAttack(budget=0.4, seed=3),
            "universal": UniversalAttack(budget=1.0, horizon=5, pattern=[[1.0, -1.0, 0.5]]),
            "random2": RandomAttack(budget=0.4, seed=4)}


def test_worst_case_is_the_per_seed_minimum_of_the_components(hopper, tmp_path):
    kw = dict(episodes=4, seed=2, max_steps=60)
    wc = evaluate_worst_case(hopper, "Hopper-v5", _suite(), **kw)
    # the components, run separately, give the same returns (same seeds) ...
    alone = {n: evaluate(hopper, "Hopper-v5", a, **kw).returns for n, a in _suite().items()}
    for n in alone:
        assert np.array_equal(wc.results[n].returns, alone[n])
    mat = np.stack(list(alone.values()))
    assert np.array_equal(wc.returns, mat.min(axis=0))
    names = list(alone)
    assert wc.winners == [names[i] for i in mat.argmin(axis=0)]
    for i, w in enumerate(wc.winners):
        assert alone[w][i] == mat[:, i].min()
    assert wc.mean_return == pytest.approx(mat.min(axis=0).mean())
    assert wc.mean_return <= mat.mean(axis=1).min()  # mean of minima <= min of means
    lo, hi = wc.ci95()
    assert lo <= wc.mean_return <= hi
    assert sum(wc.wins().values()) == 4
    # JSON: evaluate's schema (mean_return, episodes) plus the per-attack results
    data = json.loads(wc.to_json(tmp_path / "wc.json").read_text())
    assert data["mean_return"] == pytest.approx(wc.mean_return)
    assert [e["return"] for e in data["episodes"]] == pytest.approx(list(wc.returns))
    assert [e["winner"] for e in data["episodes"]] == wc.winners
    assert set(data["attacks"]) == set(names)
    assert data["attacks"]["random"]["mean_return"] == pytest.approx(alone["random"].mean())
    assert [e["seed"] for e in data["episodes"]] == wc.seeds


def test_seeded_worst_case_reproduces(hopper):
    a = evaluate_worst_case(hopper, "Hopper-v5", _suite(), episodes=3, seed=5, max_steps=40)
    b = evaluate_worst_case(hopper, "Hopper-v5", _suite(), episodes=3, seed=5, max_steps=40)
    assert np.array_equal(a.matrix, b.matrix) and a.winners == b.winners


def test_mismatched_seeds_and_empty_suites_raise(hopper):
    r1 = evaluate(hopper, "Hopper-v5", None, episodes=2, seed=0, max_steps=10)
    r2 = evaluate(hopper, "Hopper-v5", None, episodes=2, seed=1, max_steps=10)
    with pytest.raises(ValueError, match="other episode seeds"):
        WorstCaseResult(results={"a": r1, "b": r2})
    with pytest.raises(ValueError, match="at least one attack"):
        evaluate_worst_case(hopper, "Hopper-v5", {}, episodes=2)


def test_suite_from_a_threat_model_holds_every_attack_to_the_windows(hopper):
    import math

    from robust_rl.attacks.threat import parse_threat
    from robust_rl.eval.evaluate import episode_seeds
    from robust_rl.eval.suite import build_suite

    threat = parse_threat({"spatial": "l2", "temporal": "l2", "horizon": 4, "budgets": {"Hopper-v5": [0.8]},
                           "suite": {"random": {}, "mas": {"steps": 3}, "las": {"steps": 3},
                                     "universal": {"population": 4, "iterations": 1, "fit_max_steps": 15},
                                     "plan": {"candidates": 2, "iterations": 1, "tail": 2}}})
    B, seed = 0.8, 3
    suite = build_suite(threat, "Hopper-v5", B, victim=hopper, seed=seed)
    assert list(suite) == ["random", "mas", "las", "universal", "plan"]  # learned only with an adversary
    assert suite["random"].budget == pytest.approx(B / math.sqrt(4)) == suite["mas"].budget
    assert suite["las"].budget == B and suite["las"].horizon == 4 and suite["las"].steps == 3
    fit = suite["universal"].config()["fit"]
    assert not set(fit["fit_seeds"]) & set(episode_seeds(seed, 1000))  # fit and evaluation seeds disjoint
    assert fit["population"] == 4 and fit["fit_max_steps"] == 15
    assert np.allclose(suite["plan"].universal, suite["universal"].pattern)
    wc = evaluate_worst_case(hopper, "Hopper-v5", suite, episodes=2, seed=seed, max_steps=12)
    for name, res in wc.results.items():
        limit = suite[name].budget if name in ("random", "mas") else B
        assert max(r["max_window_norm"] for r in res.records) <= limit * (1 + 1e-9), name
    assert build_suite(threat, "Hopper-v5", B, victim=hopper, seed=seed, effort=2,
                       attacks=("las",))["las"].steps == 6
    with pytest.raises(ValueError, match="fit seeds .* are also evaluation seeds"):
        from robust_rl.eval.universal_fit import fit_universal

        fit_universal(hopper, "Hopper-v5", budget=B, fit_seeds=episode_seeds(0, 3)[1:], eval_seed=0)


def test_cli_worst_and_universal_under_a_threat_file(tiny_models, tmp_path, capsys):
    from robust_rl.cli import main

    model = str(tiny_models("ppo", "Hopper-v5"))
    threat = tmp_path / "t.yaml"
    threat.write_text("horizon: 4\nbudgets: {Hopper-v5: [0.5, 1.0]}\n"
                      "suite: {random: {}, las: {steps: 2}, universal: {population: 3, iterations: 1, "
                      "fit_max_steps: 10}}\n")
    out = tmp_path / "w.json"
    base = ["attack", "--agent", model, "--env", "Hopper-v5", "--episodes", "2", "--no-progress"]
    assert main([*base, "--attack", "worst", "--threat", str(threat), "--budget", "0.5", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "winner" in text and "universal" in text
    data = json.loads(out.read_text())
    assert set(data["attacks"]) == {"random", "las", "universal"} and len(data["episodes"]) == 2
    per_seed = [min(a["episodes"][i]["return"] for a in data["attacks"].values()) for i in range(2)]
    assert [e["return"] for e in data["episodes"]] == pytest.approx(per_seed)
    assert data["mean_return"] == pytest.approx(np.mean(per_seed))
    assert data["config"]["threat"] == "t" and data["config"]["budget"] == 0.5
    assert data["attacks"]["random"]["config"]["attack"]["budget"] == pytest.approx(0.25)  # B / sqrt(4)
    one = tmp_path / "u.json"
    assert main([*base, "--attack", "universal", "--threat", str(threat), "--budget", "1", "--json", str(one)]) == 0
    cfg = json.loads(one.read_text())["config"]["attack"]
    assert cfg["attack"] == "universal" and cfg["fit"]["population"] == 3 and cfg["horizon"] == 4
    capsys.readouterr()
    for bad, msg in (([*base, "--attack", "worst", "--threat", str(threat)], "needs --budget B"),
                     ([*base, "--attack", "worst", "--threat", str(threat), "--budget", "1", "--horizon", "5"],
                      "--horizon 5 contradicts"),
                     ([*base, "--attack", "learned", "--threat", str(threat), "--budget", "1"], "needs --adversary"),
                     ([*base, "--attack", "las", "--threat", str(tmp_path / "nope.yaml"), "--budget", "1"],
                      "not found")):
        assert main(bad) == 2
        err = capsys.readouterr().err.strip()
        assert msg in err and "\n" not in err
