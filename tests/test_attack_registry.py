"""The registry of attacks and the one window-to-step rule: every caller builds the same attacks as it always did.

The expected configs, budgets and outputs are literal values recorded from the callers before they were routed
through ``robust_rl.attacks.registry`` and ``robust_rl.attacks.budget.step_budget``."""

from __future__ import annotations

import argparse
import math

import numpy as np
import pytest
from test_attacks import QuadraticVictim

from robust_rl.attacks import ATTACK_NAMES, REGISTRY, is_windowed, make_attack, step_budget
from robust_rl.attacks.threat import SUITE_ATTACKS, _allowed_options, load_threat
from robust_rl.errors import UserError

GRADIENT = {"grad_mode": "autograd", "random_start": True, "step_size": 3.0, "steps": 25, "tol": 0.0001}
BASE = {"relative": False, "start_step": 0}


# -- the rule ----------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("p_t, b", [(2, 0.5), ("l2", 0.5), (math.inf, 1.0), ("linf", 1.0), (1, 0.25), ("l1", 0.25)])
def test_step_budget_known_answers(p_t, b):
    assert step_budget(1.0, 4, p_t) == b


def test_step_budget_default_is_b_over_h_and_other_known_answers():
    assert step_budget(1.0, 3) == 0.3333333333333333
    assert step_budget(1.25, 5, 2) == 0.5590169943749475  # B / √H
    assert step_budget(1.0, 5, 2) == 0.4472135954999579
    assert step_budget(0.9, 3, 2) == 0.5196152422706632
    assert step_budget(1.0, 3, 2) == 0.5773502691896258


def test_threat_step_caps_follow_their_rule():
    window, paper = load_threat("action-l2l2-h5"), load_threat("paper-l1l2-h5")
    assert (window.step_temporal, paper.step_temporal) == (2.0, 1.0)
    grid = (0.1, 0.25, 1.0, 3.0)
    assert [window.step_cap(B) for B in grid] == [0.044721359549995794, 0.11180339887498948, 0.4472135954999579,
                                                  1.3416407864998738]
    assert [paper.step_cap(B) for B in grid] == [0.02, 0.05, 0.2, 0.6]
    assert [load_threat("paper-l2l2-h10").step_cap(B) for B in grid] == [0.01, 0.025, 0.1, 0.3]


# -- the registry ------------------------------------------------------------------------------------------------
def test_registry_names_and_budget_kinds():
    assert tuple(REGISTRY) == ATTACK_NAMES[1:]
    assert [n for n in ATTACK_NAMES if is_windowed(n)] == ["las", "universal", "learned", "plan"]
    assert not is_windowed("none") and not is_windowed("random") and not is_windowed("MAS")
    assert REGISTRY["universal"].fit_options == {"period", "population", "iterations", "elite_frac", "fit_episodes",
                                                 "fit_max_steps", "fit_seed"}
    assert REGISTRY["learned"].fit_options == {"timesteps", "train_seed"}


def test_threat_suite_options_are_the_registrys_keywords():
    gradient = {"fd_eps", "grad_mode", "init_radius", "random_start", "step_size", "steps", "tol"}
    plan = gradient | {"bootstrap", "candidates", "elite_frac", "gamma", "iterations", "noise", "replan_every",
                       "start_step", "tail", "tail_policy", "tail_value", "value", "value_scale", "warm_mean",
                       "warm_start", "warm_steps"}
    expected = {"random": {"hold", "paper_code", "radius", "start_step"},
                "mas": gradient | {"project_each_step", "start_step"},
                "las": gradient | {"start_step", "warm_start", "warm_steps"},
                "universal": {"elite_frac", "fit_episodes", "fit_max_steps", "fit_seed", "iterations", "period",
                              "population", "start_step"},
                "plan": plan, "plan_universal": plan,
                "learned": {"deterministic", "obs_norm", "start_step", "timesteps", "train_seed"}}
    assert {n: _allowed_options(n) for n in SUITE_ATTACKS} == expected


@pytest.mark.parametrize("name, kwargs, cls, config", [
    ("random", dict(budget=1.0, horizon=3, spatial="l1", seed=0, steps=4, paper_code=True), "RandomAttack",
     {"attack": "random", "budget": 0.3333333333333333, "paper_code": True, "seed": 0, "spatial": "l1", **BASE}),
    ("mas", dict(budget=1.0, horizon=7, spatial="linf", steps=5, step_size=0.5, paper_code=False), "MAS",
     {"attack": "mas", "budget": 0.14285714285714285, **GRADIENT, "step_size": 0.5, "steps": 5,
      "project_each_step": False, "seed": 0, "spatial": "linf", **BASE}),
    ("mas", dict(budget=1.0, horizon=5, step_temporal="l2", seed=1), "MAS",
     {"attack": "mas", "budget": 0.4472135954999579, **GRADIENT, "project_each_step": False, "seed": 1,
      "spatial": "l2", **BASE}),
    ("random", dict(budget=0.7, seed=3), "RandomAttack",
     {"attack": "random", "budget": 0.7, "paper_code": False, "seed": 3, "spatial": "l2", **BASE}),
    ("las", dict(budget=2.0, horizon=4, temporal="l1", steps=3, relative=True, paper_code=True), "LAS",
     {"attack": "las", "budget": 2.0, **GRADIENT, "steps": 3, "horizon": 4, "seed": 0, "spatial": "l2",
      "temporal": "l1", "relative": True, "start_step": 0}),
    ("las", dict(budget=2.0), "LAS",
     {"attack": "las", "budget": 2.0, **GRADIENT, "horizon": 5, "seed": 0, "spatial": "l2", "temporal": "l2",
      **BASE}),
    ("universal", dict(budget=1.0, pattern=np.array([[0.6, -0.8]]), steps=3, paper_code=1), "UniversalAttack",
     {"attack": "universal", "budget": 1.0, "fit": {}, "horizon": 5, "pattern": [[0.2683281572999747,
      -0.35777087639996635]], "period": 1, "seed": 0, "spatial": "l2", "temporal": "l2", **BASE}),
])
def test_make_attack_builds_the_recorded_configs(name, kwargs, cls, config):
    attack = make_attack(name, **kwargs)
    assert type(attack).__name__ == cls
    got = attack.config()
    if "pattern" in got:
        got["pattern"] = np.asarray(got["pattern"]).tolist()
    assert got == config


def test_plan_config_through_the_registry():
    attack = make_attack("plan", budget=1.5, horizon=3, candidates=2, tail=4, replan_every=3, paper_code=True)
    assert attack.config() == {"attack": "plan", "budget": 1.5, **GRADIENT, "horizon": 3, "seed": 0, "spatial": "l2",
                               "temporal": "l2", **BASE, "candidates": 2, "iterations": 1, "tail": 4,
                               "elite_frac": 0.25, "noise": 0.3, "bootstrap": True, "value": None,
                               "replan_every": 3, "universal": None}


def test_registry_errors_name_the_value_and_the_fix():
    with pytest.raises(UserError, match="unknown attack 'nope'; use one of none, random"):
        make_attack("nope", budget=1.0)
    with pytest.raises(UserError, match="attack 'mas' needs a budget"):
        make_attack("mas")
    with pytest.raises(UserError, match="attack 'universal' needs a pattern; fit one with"):
        make_attack("universal", budget=1.0)
    with pytest.raises(UserError, match="attack 'learned' needs an adversary: pass --adversary DIR"):
        make_attack("learned", budget=1.0)
    with pytest.raises(UserError, match="horizon must be an integer >= 1, got 0"):
        make_attack("random", budget=1.0, horizon=0)
    assert make_attack("none") is None


# -- the callers -------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("threat, b, spatial, candidates, replan", [
    ("action-l2l2-h5", 0.5590169943749475, "l2", 8, {"replan_every": 5}),
    ("paper-l1l2-h5", 0.25, "l1", 16, {}),
])
def test_build_suite_builds_the_recorded_attacks(threat, b, spatial, candidates, replan):
    from robust_rl.eval.suite import build_suite

    suite = build_suite(threat, "LunarLanderContinuous-v3", 1.25, victim=None, seed=7,
                        attacks=("random", "mas", "las", "plan"), effort=2, quick=True)
    common = {"seed": 7, "spatial": spatial, **BASE}
    assert suite["random"].config() == {"attack": "random", "budget": b, "paper_code": False, **common}
    assert suite["mas"].config() == {"attack": "mas", "budget": b, **GRADIENT, "steps": 50, "project_each_step": False,
                                     **common}
    windowed = {"budget": 1.25, "horizon": 5, "temporal": "l2", **common}
    assert suite["las"].config() == {"attack": "las", **GRADIENT, "steps": 50, **windowed}
    assert suite["plan"].config() == {"attack": "plan", **GRADIENT, **windowed, "candidates": candidates,
                                      "iterations": 1, "tail": 30, "elite_frac": 0.25, "noise": 0.3,
                                      "bootstrap": True, "value": None, "universal": None, **replan}


def _args(**kw):
    base = dict(attack="las", spatial="l2", temporal="l2", budget=1.0, horizon=None, relative=False, steps=None,
                step_size=None, candidates=None, iterations=None, tail=None, adversary=None, env="Hopper-v5", seed=0,
                threat=None)
    return argparse.Namespace(**{**base, **kw})


@pytest.mark.parametrize("kw, budget", [
    (dict(attack="mas", steps=4), 0.4472135954999579),  # B / √5: the main track's rule
    (dict(attack="random", horizon=10, temporal="l1"), 0.1),  # B / H under an l1 temporal norm
    (dict(attack="random", spatial="linf", budget=0.3, relative=True), 0.13416407864998736),
    (dict(attack="las", horizon=4), 1.0),
])
def test_cli_attacks_get_the_recorded_budgets(kw, budget):
    from robust_rl.cli.attack import attack_from_args

    attack = attack_from_args(_args(**kw))
    assert attack.budget == budget
    assert getattr(attack, "horizon", None) == (kw.get("horizon", 5) if kw["attack"] == "las" else None)


@pytest.mark.parametrize("cfg, budget", [
    ({"attack": "mas", "budget": 1.0, "horizon": 4}, 0.25),  # per_step_from_window: b = B / H
    ({"attack": "mas", "budget": 1.0, "horizon": 4, "per_step_from_window": False}, 1.0),
    ({"attack": "random", "budget": 0.5, "hold": True, "radius": "uniform", "spatial": "l1"}, 0.5),
    ({"attack": "las", "budget": 1.0, "horizon": 4, "steps": 3}, 1.0),
])
def test_training_adversaries_get_the_recorded_budgets(cfg, budget):
    from robust_rl.train.adversarial import build_attack

    attack = build_attack(cfg, seed=5)
    assert attack.budget == budget and attack.seed == 5


def test_alternating_population_members_get_the_recorded_budgets():
    from robust_rl.train.alternating import population_for

    pop = population_for({"attack": "learned", "budget": 0.9, "horizon": 3, "temporal": "l2",
                          "atla": {"weights": {"bias": 0.1}}}, seed=2)
    assert set(pop.names) == {"las", "random", "bias"}
    members = {n: pop._members[n] for n in pop.names}
    assert members["las"][0].budget == 0.9 and members["las"][0].horizon == 3
    for name, seed in (("random", 2), ("bias", 3)):
        attack, _weight, factor = members[name][:3]
        assert attack.budget == 0.5196152422706632 and factor == 0.5773502691896258 and attack.seed == seed


# -- outputs -----------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name, kwargs, first", [
    ("random", dict(budget=1.0, horizon=5, seed=1),
     [0.07270731353626222, 0.17285989735150126, 0.06952051816527342, -0.15811422511477727, 0.10984832669493093,
      0.05415936612144994, -0.12327232346341499, 0.13341157887403943, 0.08369757995466257, 0.09465801705793835,
      0.009146874398058752, 0.1759437253652576]),
    ("random", dict(budget=0.5, hold=True, seed=2, spatial="l1"),
     [0.07531473851213395, -0.12688610996162653, 0.29779915152623954, 0.10849657201418307, 0.18604291928860625,
      -0.20546050869721064, -0.1334488585238751, 0.09403749197936741, 0.27251364949675744, 0.10345672036655522,
      0.33240063881787646, 0.06414264081556822]),
    ("mas", dict(budget=1.0, horizon=5, steps=10, step_size=0.3, seed=0),
     [0.04447987618776532, 0.17162357828073804, 0.09255748479964471, -0.04105065495817558, -0.17328463327510765,
      -0.09103449674830015, 0.045056280501040734, 0.17206974001713013, 0.09144362283860362, -0.045206897333487164,
      -0.17189338344279487, -0.09170060611614216]),
])
def test_per_step_attacks_give_the_recorded_deltas(name, kwargs, first):
    victim = QuadraticVictim(d=3, seed=1)
    attack = make_attack(name, **kwargs)
    attack.reset(4, victim.action_space)
    obs = np.zeros((4, 1))
    delta = attack.perturb(victim, obs, victim.act(obs))
    np.testing.assert_allclose(delta.ravel(), first, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("name, kwargs, returns, first", [
    ("las", dict(budget=1.0, horizon=5, steps=5), [19.930581708745514, 10.98418942774624],
     [0.09751302567126056, -0.11756970267208744, -0.08664688822528031, 0.39486316990244014]),
    ("plan", dict(budget=1.0, horizon=5, candidates=3, iterations=2, tail=4, replan_every=2, steps=3),
     [18.874921573818796, 9.78930685275138],
     [-0.2982568545868378, -0.08546372196221591, 0.13412613259929762, 0.20214453374419802]),
])
def test_windowed_attacks_give_the_recorded_episodes(name, kwargs, returns, first):
    from robust_rl.agents import load_agent
    from robust_rl.eval import evaluate

    victim = load_agent("zoo:ppo-LunarLanderContinuous-v3")
    res = evaluate(victim, "LunarLanderContinuous-v3", make_attack(name, **kwargs), episodes=2, seed=0, n_envs=2,
                   max_steps=12, trace=True, progress=False)
    np.testing.assert_allclose([r["return"] for r in res.records], returns, rtol=1e-9)
    deltas = np.array([t["delta"] for t in res.traces], dtype=np.float64)
    np.testing.assert_allclose(deltas[:2].ravel(), first, rtol=1e-9, atol=1e-12)


# -- callers routed through the registry later: fits, the value fit's scaled patterns, training --------------------
LANDER = "LunarLanderContinuous-v3"


@pytest.fixture(scope="module")
def lander():
    from robust_rl.agents import load_agent

    return load_agent("zoo:ppo-LunarLanderContinuous-v3")


@pytest.fixture(scope="module")
def fitted(lander):
    from robust_rl.eval.universal_fit import fit_universal

    return fit_universal(lander, LANDER, budget=1.0, horizon=5, temporal="l1", period=2, population=6, iterations=2,
                         fit_episodes=1, fit_max_steps=12, seed=3, fit_seed=1)


def _episodes(victim, attack):
    from robust_rl.eval import evaluate

    res = evaluate(victim, LANDER, attack, episodes=2, seed=0, n_envs=2, max_steps=10, trace=True, progress=False)
    return [r["return"] for r in res.records], res.traces[0]["delta"]


def test_fit_universal_builds_the_recorded_attack(fitted):
    from robust_rl.attacks.universal import UniversalAttack

    config = fitted.config()
    assert type(fitted) is UniversalAttack
    assert {k: v for k, v in config.items() if k not in ("fit", "pattern")} == {
        "attack": "universal", "budget": 1.0, "spatial": "l2", "relative": False, "start_step": 0, "seed": 3,
        "horizon": 5, "temporal": "l1", "period": 2}
    np.testing.assert_allclose(config["pattern"], [[-0.2548641679440284, 0.003993747834986389],
                                                   [-0.11760659032754248, -0.0034374152689660552]], rtol=1e-9)
    assert config["fit"]["fit_seeds"] == [907189440]
    np.testing.assert_allclose(config["fit"]["history"], [0.10125258491341393, -0.2798828338299], rtol=1e-9)


@pytest.mark.parametrize("scale, returns, first", [
    (0.5, [16.596407445900827, 14.268941701527842], [-0.1274320839720142, 0.0019968739174931944]),
    (2.0, [13.436665526832705, 10.875855717390742], [-0.5097283358880568, 0.007987495669972778]),
])
def test_scaled_universals_give_the_recorded_episodes(lander, fitted, scale, returns, first):
    from robust_rl.eval.value_fit import scaled_universals

    (attack,) = scaled_universals(fitted, (scale,))
    assert (type(attack).__name__, attack.budget, attack.seed, attack.horizon, attack.spatial_p,
            attack.temporal_p, attack.start_step) == ("UniversalAttack", scale, 0, 5, 2.0, 1.0, 0)
    np.testing.assert_array_equal(attack.unit, fitted.unit)
    got_returns, got_first = _episodes(lander, attack)
    np.testing.assert_allclose(got_returns, returns, rtol=1e-9)
    np.testing.assert_allclose(got_first, first, rtol=1e-9, atol=1e-12)


def test_select_checkpoint_gives_the_recorded_scores(lander):
    import json
    from pathlib import Path

    from robust_rl.train.adversary import select_checkpoint

    adv = Path(__file__).resolve().parents[1] / "results" / "adversaries" / "ppo-LunarLanderContinuous-v3"
    card = json.loads((adv / "card.json").read_text())
    card = {**card, "checkpoints": card["checkpoints"][:2], "threat": {**card["threat"], "budgets": [0.5, 2.0]}}
    sel = select_checkpoint(lander, LANDER, adv, card, episodes=1, seed=2, per_budget=True)
    assert sel == {"chosen": "checkpoints/step_25000", "episodes_per_budget": 1, "seed_stream": 2998,
                   "deterministic_policy": True,
                   "victim_return_on_training_seeds": {"checkpoints/step_0": -33.43, "checkpoints/step_25000": -35.35},
                   "per_budget": {
                       "0.5": {"chosen": "checkpoints/step_25000", "victim_return_on_training_seeds": {
                           "checkpoints/step_0": 196.32, "checkpoints/step_25000": 193.59}},
                       "2": {"chosen": "checkpoints/step_25000", "victim_return_on_training_seeds": {
                           "checkpoints/step_0": -263.17, "checkpoints/step_25000": -264.29}}}}


def test_plan_demos_give_the_recorded_steps(lander):
    from robust_rl.train.distill import collect_plan_demos

    demos = collect_plan_demos(lander, LANDER, budgets=(0.5, 1.0), budget_scale=1.0, episodes=2, seed=4,
                               plan_options={"tail": 2, "candidates": 2}, max_steps=8, universal_u=[0.2, -0.1])
    assert demos["stats"]["per_budget"] == [{"budget": 0.5, "returns": [10.6, 6.41], "lengths": [8, 8]},
                                            {"budget": 1.0, "returns": [4.78, 15.25], "lengths": [8, 8]}]
    assert demos["X"].shape == (32, 13)
    np.testing.assert_allclose(demos["U"][:3], [[-0.04386525694960333, -0.41182342272596667], [0.2, -0.1],
                                                [-0.014571173342707742, -0.4235335842598971]], rtol=1e-9, atol=1e-12)


def test_grid_step_rules_are_the_one_rule():
    from robust_rl.eval.grid import STEP_BUDGET_RULES

    rules = {name: [rule(B, H) for B in (0.1, 1.5, 3) for H in (1, 2, 3, 5, 10)]
             for name, rule in STEP_BUDGET_RULES.items()}
    assert rules == {  # B / H, B / math.sqrt(H) and B, as the rules were written before step_budget
        "B/H": [0.1, 0.05, 0.03333333333333333, 0.02, 0.01, 1.5, 0.75, 0.5, 0.3, 0.15, 3.0, 1.5, 1.0, 0.6, 0.3],
        "B/sqrt(H)": [0.1, 0.07071067811865475, 0.05773502691896258, 0.044721359549995794, 0.03162277660168379, 1.5,
                      1.0606601717798212, 0.8660254037844387, 0.6708203932499369, 0.4743416490252569, 3.0,
                      2.1213203435596424, 1.7320508075688774, 1.3416407864998738, 0.9486832980505138],
        "B": [0.1] * 5 + [1.5] * 5 + [3.0] * 5}


class _OneStepEnv:
    """An adversary env whose episodes end after one step with reward −u[0]."""

    def reset(self, options=None):
        return None, {}

    def step(self, u):
        return None, -float(u[0]), True, False, {}

    def close(self):
        pass


def test_constant_search_keeps_its_own_radius():
    """The constant search's radius is H^(-1/p_t), not step_budget(1, H, p_t) (the last bit differs at H = 3)."""
    from robust_rl.train.distill import constant_search

    out = constant_search(_OneStepEnv, d=2, horizon=3, spatial="l2", temporal="l2", budgets=[1.0], episodes=1,
                          candidates=4, seed=0)
    assert out["nominal_direction_radius"] == 0.5773502691896257 != step_budget(1.0, 3, 2)
