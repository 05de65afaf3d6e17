"""The cascade worst case (protocol 4, in the manner of AutoAttack), with known answers.

Attacks run cheapest first; each runs only on the seeds whose worst case so far is above the threshold (the env's
R_low on the leaderboard). Episodes run independently (the attack re-seeded per episode), so a seed the cascade
runs gets exactly the full suite's result, and the floored score is the full suite's.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from robust_rl.agents import load_agent
from robust_rl.attacks import RandomAttack
from robust_rl.attacks.las import LAS
from robust_rl.attacks.mas import MAS
from robust_rl.attacks.threat import ThreatModel
from robust_rl.eval.result import EvalResult
from robust_rl.eval.worst_case import WorstCaseResult, evaluate_worst_case, run_independent
from robust_rl.leaderboard import assemble_entry
from robust_rl.leaderboard import protocol as P
from robust_rl.leaderboard.normalise import constants, normalise
from robust_rl.leaderboard.score import cascade_counts, cascade_mask, floored
from robust_rl.leaderboard.validate import check_entry_consistency, recompute

ENV = "LunarLanderContinuous-v3"


@pytest.fixture(scope="module")
def lander(tiny_models):
    return load_agent(tiny_models("ppo", ENV))


def _suite():
    """Cheap and seeded: random, then MAS and LAS with two gradient steps each."""
    return {"random": RandomAttack(budget=1.0, seed=3), "mas": MAS(budget=1.0, steps=2, seed=4),
            "las": LAS(budget=2.0, horizon=5, steps=2, seed=5)}


def _rec(seed, ret):
    return {"episode": 0, "seed": seed, "return": float(ret), "length": 1, "terminated": True, "spent_l1": 0.0,
            "spent_l2": 0.0, "max_window_norm": 0.0, "clip_loss": 0.0, "mass": [0.0]}


# -- the pure pieces ----------------------------------------------------------------------------------------
def test_cascade_mask_skips_exactly_the_seeds_at_or_below_the_threshold():
    nan = np.nan
    # seeds:  0: above everywhere; 1: the first attack takes it to the threshold exactly (skipped after);
    #         2: the second attack takes it below (skipped by the third); 3: below from the start
    table = [[5.0, 0.0, 4.0, -3.0],
             [6.0, nan, -1.0, nan],
             [2.0, nan, nan, nan]]
    run = cascade_mask(table, 0.0)
    assert run.tolist() == [[True, True, True, True], [True, False, True, False], [True, False, False, False]]
    assert cascade_counts(["a", "b", "c"], table) == {"a": {"ran": 4, "won": 2}, "b": {"ran": 2, "won": 1},
                                                       "c": {"ran": 1, "won": 1}}


def test_worst_case_result_takes_minima_and_winners_over_the_attacks_that_ran():
    seeds = [11, 12, 13]
    first = EvalResult(records=[_rec(11, 5.0), _rec(12, -2.0), _rec(13, 1.0)], config={})
    second = EvalResult(records=[_rec(11, 3.0), _rec(13, 1.0)], config={})  # skipped seed 12; ties seed 13
    wc = WorstCaseResult(results={"a": first, "b": second}, seeds=seeds)
    assert wc.returns.tolist() == [3.0, -2.0, 1.0]
    assert wc.winners == ["b", "a", "a"]  # a skipped pair never wins, a tie goes to the attack listed first
    assert wc.cascade() == {"a": {"ran": 3, "won": 2}, "b": {"ran": 2, "won": 1}}
    assert [r["returns"]["b"] for r in wc.records] == [3.0, None, 1.0]
    data = wc.to_dict()
    assert data["cascade"] == wc.cascade() and data["attack_means"] == {"a": pytest.approx(4 / 3), "b": 2.0}
    with pytest.raises(ValueError, match="not a subsequence"):
        WorstCaseResult(results={"a": first, "b": EvalResult(records=[_rec(13, 0.0), _rec(11, 0.0)], config={})},
                        seeds=seeds)
    with pytest.raises(ValueError, match="no attack ran on seed"):
        WorstCaseResult(results={"b": second}, seeds=seeds)


# -- on a real env: the cascade against the full suite ---------------------------------------------------------
def test_independent_episodes_do_not_depend_on_the_other_seeds(lander):
    seeds = [101, 202, 303]
    alone = run_independent(lander, ENV, RandomAttack(budget=1.0, seed=3), seeds[2:], max_steps=80)
    together = run_independent(lander, ENV, RandomAttack(budget=1.0, seed=3), seeds, max_steps=80)
    a, b = alone.records[0], together.records[2]
    assert a["seed"] == b["seed"] == 303
    assert {k: v for k, v in a.items() if k != "episode"} == {k: v for k, v in b.items() if k != "episode"}


@pytest.fixture(scope="module")
def full_and_cascade(lander):
    kw = dict(episodes=6, seed=0, max_steps=120, independent=True)
    full = evaluate_worst_case(lander, ENV, _suite(), **kw)
    # a threshold between the first attack's returns, so that some seeds are skipped and some are not
    threshold = float(np.median(full.results["random"].returns))
    cascade = evaluate_worst_case(lander, ENV, _suite(), cascade_below=threshold, **kw)
    return full, cascade, threshold


def test_the_cascade_skips_exactly_the_seeds_at_or_below_the_threshold(full_and_cascade):
    full, cascade, threshold = full_and_cascade
    mat = full.matrix
    # known answer from the full suite: attack k runs on seed i iff min over attacks before k > threshold
    expect = np.ones_like(mat, dtype=bool)
    for k in range(1, mat.shape[0]):
        expect[k] = mat[:k].min(axis=0) > threshold
    assert 0 < (~expect).sum() < expect[1:].size  # the case skips some pairs and runs others
    assert cascade.ran.tolist() == expect.tolist()
    assert cascade.config["cascade_below"] == threshold
    # every pair it ran is the full suite's, bit for bit (independent episodes)
    assert np.array_equal(cascade.matrix[expect], mat[expect])


def test_the_floored_worst_case_equals_the_full_suites(full_and_cascade):
    full, cascade, threshold = full_and_cascade
    # the floor at the threshold (R_low's role): max(W - R, 0) per seed, and its mean (the floored score)
    f_full, f_cascade = np.maximum(full.returns - threshold, 0.0), np.maximum(cascade.returns - threshold, 0.0)
    assert np.array_equal(f_full, f_cascade)
    assert f_full.mean() == f_cascade.mean()
    above = full.returns > threshold  # where the worst case survives, it is the full suite's exactly
    assert np.array_equal(cascade.returns[above], full.returns[above])
    assert np.all(cascade.returns[~above] <= threshold)


def test_per_attack_ran_and_won_counts(full_and_cascade):
    full, cascade, threshold = full_and_cascade
    mat = full.matrix
    counts = cascade.cascade()
    ran = [int((mat[:k].min(axis=0) > threshold).sum()) if k else mat.shape[1] for k in range(mat.shape[0])]
    assert [counts[n]["ran"] for n in full.names] == ran
    winners = cascade.winners
    assert [counts[n]["won"] for n in full.names] == [winners.count(n) for n in full.names]
    assert sum(c["won"] for c in counts.values()) == mat.shape[1]
    for i, w in enumerate(winners):  # each winner ran on its seed and reached the cascade's minimum there
        assert cascade.matrix[full.names.index(w), i] == cascade.returns[i]


def test_a_cascade_needs_independent_episodes_and_a_finite_threshold(lander):
    with pytest.raises(ValueError, match="independent=True"):
        evaluate_worst_case(lander, ENV, _suite(), episodes=2, cascade_below=0.0)
    with pytest.raises(ValueError, match="cascade_below must be a finite return"):
        evaluate_worst_case(lander, ENV, _suite(), episodes=2, independent=True, cascade_below=float("nan"))


def test_an_attack_left_with_no_seed_runs_on_none(lander):
    wc = evaluate_worst_case(lander, ENV, _suite(), episodes=2, seed=0, max_steps=30, independent=True,
                             cascade_below=1e9)  # everything is below: only the first attack runs
    assert wc.cascade() == {"random": {"ran": 2, "won": 2}, "mas": {"ran": 0, "won": 0},
                            "las": {"ran": 0, "won": 0}}
    assert wc.attack_means()["mas"] is None
    json.dumps(wc.to_dict())  # no NaN in the JSON


# -- the leaderboard: scoring, validation and the cells --------------------------------------------------------
def _cells_with(full_table, names, budgets, threshold):
    """Per budget the full suite's table, and the cascade's (None where it skips)."""
    full, cascaded = [], []
    for b, table in zip(budgets, full_table):
        run = cascade_mask(table, threshold)
        full.append({"budget": b, "attacks": {n: list(map(float, table[k])) for k, n in enumerate(names)}})
        cascaded.append({"budget": b, "attacks": {n: [float(v) if ok else None for v, ok in zip(table[k], run[k])]
                                                  for k, n in enumerate(names)}})
    return full, cascaded


def test_the_floored_score_and_survival_equal_the_full_suites():
    r_low = constants(ENV)["r_low"]  # -224.9; failure return 0
    names = ["random", "universal", "learned", "mas", "las", "plan"]
    rng = np.random.default_rng(0)
    tables = [rng.uniform(-400.0, 250.0, (len(names), 20)), rng.uniform(-600.0, 200.0, (len(names), 20))]
    full, cascaded = _cells_with(tables, names, [1.0, 2.0], r_low)
    assert any(None in c["attacks"]["plan"] for c in cascaded)
    b_full, auc_full, extra_full = P.score_budgets(ENV, full, 20, version="4")
    b_cas, auc_cas, extra_cas = P.score_budgets(ENV, cascaded, 20, version="4")
    assert auc_cas["mean"] == auc_full["mean"] and auc_cas["ci95"] == auc_full["ci95"]
    assert auc_cas["per_budget"] == auc_full["per_budget"]
    assert extra_cas == extra_full  # success rates, breaking budgets, radius
    for bf, bc in zip(b_full, b_cas):
        assert bc["worst"]["floored"] == bf["worst"]["floored"]
        w_full, w_cas = np.array(bf["worst"]["returns"]), np.array(bc["worst"]["returns"])
        assert np.array_equal(floored(normalise(ENV, w_full)), floored(normalise(ENV, w_cas)))
        assert np.all(w_cas >= w_full)  # unfloored, a skipped seed keeps the cheaper attack's value
        assert bc["cascade"] == cascade_counts(names, np.array([[np.nan if v is None else v for v in
                                                                bc["attacks"][n]["returns"]] for n in names]))
        assert bc["cascade"]["random"]["ran"] == 20
        assert sum(c["won"] for c in bc["cascade"].values()) == 20
        ran = [v for v in bc["attacks"]["plan"]["returns"] if v is not None]
        assert bc["attacks"]["plan"]["mean"] == pytest.approx(np.mean(ran))


def test_protocol_3_refuses_nulls_and_has_no_cascade_block():
    names = ["random", "mas"]
    full, cascaded = _cells_with([np.array([[-300.0, 50.0, -150.0], [-350.0, 40.0, -90.0]])], names, [1.0],
                                 constants(ENV)["r_low"])
    blocks, _, extra = P.score_budgets(ENV, full, 3, version="3")
    assert "cascade" not in blocks[0] and extra == {}
    with pytest.raises(ValueError, match="only protocol 4's cascade skips seeds"):
        P.score_budgets(ENV, cascaded, 3, version="3")


def _protocol_4_entry(attacks_at):
    """A quick protocol-4 entry on the main track's LunarLander grid, every budget from ``attacks_at(B)``."""
    from robust_rl.leaderboard.validate import known_threat, protocol_attacks

    tm = known_threat(P.DEFAULT_THREAT)
    seeds = P.protocol_seeds(quick=True)
    names = P.cascade_attacks(protocol_attacks(tm))
    cells = []
    for b in tm.budgets_for(ENV):
        table = attacks_at(b, names)
        run = cascade_mask(table, P.cascade_threshold(ENV))
        cells.append({"budget": float(b), "attacks": {n: [float(v) if ok else None for v, ok in
                                                          zip(table[k], run[k])] for k, n in enumerate(names)}})
    entry = assemble_entry(name="x", env_id=ENV, algo="ppo", threat=tm.name, model_sha256="ab" * 32,
                           obs_norm_sha256=None, quick=True, seeds=seeds, clean_returns=[200.0] * 3, cells=cells,
                           flags=[], versions={"robust_rl": "0"}, commit="0" * 40, extra={"effort": None})
    entry["flags"] = recompute(entry)["flags"]
    return entry


def _steep(b, names):
    """Three seeds: the first attack breaks seed 0 past R_low, the third breaks seed 1, seed 2 survives."""
    t = np.full((len(names), 3), 150.0 - 10.0 * b)
    t[0, 0] = -400.0 - b  # LunarLander's R_low is -224.9
    t[2, 1] = -300.0 - b
    return t


def test_check_entry_consistency_accepts_the_cascade_and_refuses_edits():
    entry = _protocol_4_entry(_steep)
    check_entry_consistency(entry)
    cell = entry["budgets"][0]
    names = list(cell["attacks"])
    assert names == P.cascade_attacks(names) and names[0] == "random"
    # random breaks seed 0 and ties seed 2 (listed first, it wins the tie); the third attack breaks seed 1
    assert cell["cascade"]["random"] == {"ran": 3, "won": 2}
    assert cell["cascade"][names[1]] == {"ran": 2, "won": 0} and cell["cascade"][names[2]] == {"ran": 2, "won": 1}
    assert all(cell["cascade"][n] == {"ran": 1, "won": 0} for n in names[3:])  # only seed 2 is left
    # a null where the cascade runs the attack
    bad = json.loads(json.dumps(entry))
    bad["budgets"][0]["attacks"][names[1]]["returns"][2] = None
    with pytest.raises(ValueError, match=r"returns\[2\] is null, but the cascade runs it"):
        check_entry_consistency(bad)
    # a return where the cascade skips it
    bad = json.loads(json.dumps(entry))
    bad["budgets"][0]["attacks"][names[1]]["returns"][0] = 100.0
    with pytest.raises(ValueError, match=r"returns\[0\] has a return, but the cascade skips it"):
        check_entry_consistency(bad)
    # the attacks in another order than the cascade's
    bad = json.loads(json.dumps(entry))
    bad["budgets"][0]["attacks"] = dict(reversed(list(bad["budgets"][0]["attacks"].items())))
    with pytest.raises(ValueError, match="not in the cascade's order"):
        check_entry_consistency(bad)
    # an edited cascade block
    bad = json.loads(json.dumps(entry))
    bad["budgets"][0]["cascade"]["random"]["won"] = 3
    with pytest.raises(ValueError, match="cascade"):
        check_entry_consistency(bad)


def test_entry_schema_allows_null_returns_and_the_cascade_block():
    import jsonschema

    from robust_rl.leaderboard.entry import schema

    full = schema()
    cell_schema = {**full["properties"]["budgets"]["items"], "$defs": full["$defs"]}
    cell = _protocol_4_entry(_steep)["budgets"][0]
    jsonschema.validate(cell, cell_schema)
    bad = json.loads(json.dumps(cell))
    bad["cascade"]["random"]["ran"] = -1
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, cell_schema)


def _threat_file(tmp_path):
    path = tmp_path / "cheap.yaml"
    path.write_text("name: cheap\nspatial: l2\ntemporal: l2\nhorizon: 5\nrelative: false\n"
                    f"budgets:\n  {ENV}: [1.0, 2.0]\n"
                    "suite:\n  random: {}\n  mas: {steps: 2, step_size: 3.0}\n")
    from robust_rl.attacks.threat import load_threat

    return load_threat(path)


def test_plan_cells_cascade_from_protocol_4_only(tmp_path, tiny_models):
    from robust_rl.leaderboard.submit import plan_cells

    tm = _threat_file(tmp_path)
    model = tiny_models("ppo", ENV)
    from pathlib import Path

    kw = dict(model=Path(model), env_id=ENV, algo="ppo", name="x", obs_norm=None, threat=tm, quick=False,
              adversary_dir=tmp_path / "adv", code={"version": "0", "commit": None})
    _, old = plan_cells(protocol_version="3", **kw)
    _, new = plan_cells(protocol_version="4", **kw)
    for c in old:  # protocol 3: the cells as they were (no cascade key, the suite's order)
        assert "cascade_below" not in c
        if c["kind"] in ("budget", "effort"):
            assert c["attacks"] == ["random", "mas", "learned"]
    for c in new:
        if c["kind"] in ("budget", "effort"):  # the effort cell runs the same cascade
            assert c["cascade_below"] == constants(ENV)["r_low"]
            assert c["attacks"] == ["random", "learned", "mas"]
        else:
            assert "cascade_below" not in c


def test_cell_body_runs_protocol_3_batched_and_protocol_4_as_the_cascade(tmp_path, tiny_models, monkeypatch):
    from pathlib import Path

    import robust_rl.leaderboard.cells as C
    import robust_rl.leaderboard.submit as S
    from robust_rl.eval.suite import build_suite

    tm = _threat_file(tmp_path)
    model = tiny_models("ppo", ENV)
    kw = dict(model=Path(model), env_id=ENV, algo="ppo", name="x", obs_norm=None, threat=tm, quick=True,
              adversary_dir=tmp_path / "adv", code={"version": "0", "commit": None})
    for version in ("3", "4"):
        victim = load_agent(model)
        if version == "4":  # what _cell_body does under protocol 4 (actions only)
            getattr(victim, "unit_scale_surrogate", lambda: None)()
        _, cells = S.plan_cells(protocol_version=version, **kw)
        cell = next(c for c in cells if c["kind"] == "budget" and c["budget"] == 2.0)
        cell = {**cell, "attacks": [a for a in cell["attacks"] if a != "learned"], "adversary": None}
        if version == "4":
            cell["cascade_below"] = -150.0  # a threshold the untrained lander crosses on some seeds
        out = C._cell_body(cell)
        attacks = build_suite(tm, ENV, 2.0, victim=victim, seed=P.SEED, quick=True, attacks=("random", "mas"),
                              **P.plan_bootstrap(version, ENV))
        if version == "3":  # exactly the batched worst case, no cascade
            want = evaluate_worst_case(victim, ENV, attacks, episodes=3, seed=P.SEED, deterministic=True)
            assert out["attacks"] == {n: [float(r["return"]) for r in res.records] for n, res in want.results.items()}
            assert "cascade" not in out
        else:
            want = evaluate_worst_case(victim, ENV, attacks, episodes=3, seed=P.SEED, deterministic=True,
                                       independent=True, cascade_below=-150.0)
            assert out["attacks"] == {n: [r["returns"][n] for r in want.records] for n in want.names}
            assert out["cascade"] == want.cascade() and out["cascade"]["random"]["ran"] == 3


def test_plan_universal_is_plan_with_the_universal_tail(lander):
    from robust_rl.attacks.plan import PlanAttack
    from robust_rl.attacks.universal import UniversalAttack
    from robust_rl.eval.suite import ORDER, PLAN_UNIVERSAL_TAIL, build_suite

    assert ORDER.index("plan_universal") == ORDER.index("plan") + 1
    uni = UniversalAttack(budget=1.0, horizon=5, pattern=[[1.0, -0.5]])
    tm = ThreatModel(name="t", budgets={ENV: (1.0,)}, suite={"universal": {}, "plan": {}, "plan_universal": {}})
    out = build_suite(tm, ENV, 1.0, victim=lander, universal=uni, plan_value="critic",
                      attacks=("universal", "plan", "plan_universal"))
    assert list(out) == ["universal", "plan", "plan_universal"]
    pu, plan = out["plan_universal"], out["plan"]
    assert isinstance(pu, PlanAttack) and pu.tail_policy == "universal" and pu.tail == PLAN_UNIVERSAL_TAIL
    assert plan.tail_policy == "candidate" and plan.name == "plan"
    assert pu.config()["attack"] == "plan_universal"
    assert np.array_equal(pu.universal, plan.universal)
    # the stronger plan is built only when the threat lists it
    assert "plan_universal" not in build_suite(ThreatModel(name="t", budgets={ENV: (1.0,)},
                                                           suite={"universal": {}, "plan": {}}),
                                               ENV, 1.0, victim=lander, universal=uni, plan_value="critic")
    with pytest.raises(ValueError, match="list universal in the suite too"):
        build_suite(ThreatModel(name="t", budgets={ENV: (1.0,)}, suite={"plan_universal": {}}), ENV, 1.0,
                    victim=lander, plan_value="critic")
    with pytest.raises(ValueError, match="remove its tail_policy option"):
        threat = ThreatModel(name="t", budgets={ENV: (1.0,)}, suite={"plan_universal": {"tail_policy": "candidate"}})
        build_suite(threat, ENV, 1.0, victim=lander, universal=uni, plan_value="critic")


def test_cascade_order_is_cheapest_first_and_keeps_unknown_names():
    assert P.cascade_attacks(["random", "mas", "las", "universal", "plan", "plan_universal", "learned"]) == \
        ["random", "universal", "learned", "mas", "las", "plan", "plan_universal"]
    assert P.cascade_attacks(["mas", "custom", "random"]) == ["random", "mas", "custom"]
    for env in ("Hopper-v5", "Walker2d-v5", "HalfCheetah-v5", "BipedalWalker-v3", ENV):
        P.cascade_threshold(env)  # R_low lies below every env's failure return
