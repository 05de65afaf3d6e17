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
