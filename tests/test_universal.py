"""Universal perturbation: fits every window by construction (all offsets, multi-dim), zero state dependence."""

import math

import numpy as np
import pytest

from robust_rl.agents import load_agent
from robust_rl.attacks import make_attack
from robust_rl.attacks.universal import UniversalAttack, unit_pattern, window_norms
from robust_rl.eval import evaluate

P_ORDER = {"l1": 1.0, "l2": 2.0, "linf": math.inf}


def _all_windows(norms, H, pt):
    """Brute force: the temporal norm of every window of H consecutive steps (every start, not just k*H)."""
    return np.array([np.linalg.norm(norms[s:s + H], ord=pt) for s in range(0, len(norms) - H + 1)])


def test_constant_delta_has_the_closed_form_norm():
    for ps, pt, H in (("l2", "l2", 5), ("l1", "l1", 4), ("linf", "l2", 3), ("l2", "l1", 7)):
        att = UniversalAttack(budget=2.0, horizon=H, spatial_p=ps, temporal_p=pt, pattern=[[3.0, -1.0, 0.5]])
        norm = np.linalg.norm(att.unit[0] * 2.0, ord=P_ORDER[ps])
        assert norm == pytest.approx(2.0 / H ** (1.0 / P_ORDER[pt]), rel=1e-12)
        assert att.unit[0] / np.linalg.norm(att.unit[0]) == pytest.approx(np.array([3, -1, 0.5]) / math.sqrt(10.25))


@pytest.mark.parametrize("ps,pt", [("l2", "l2"), ("l1", "l2"), ("l2", "l1"), ("linf", "l1")])
@pytest.mark.parametrize("period", [1, 2, 3, 5, 7, 12])
def test_pattern_fits_every_window_at_every_offset(ps, pt, period):
    rng = np.random.default_rng(period)
    H, B, d = 5, 0.7, 4
    raw = rng.normal(size=(period, d)) * rng.exponential(size=(period, 1)) * 10
    att = UniversalAttack(budget=B, horizon=H, spatial_p=ps, temporal_p=pt, pattern=raw)
    seq = np.tile(att.pattern, (60 // period + 2, 1))[:60]  # 60 steps of the cycle
    norms = np.linalg.norm(seq, ord=P_ORDER[ps], axis=-1)
    wins = _all_windows(norms, H, P_ORDER[pt])
    assert wins.max() <= B * (1 + 1e-12)
    assert wins.max() >= B * (1 - 1e-12)  # and the worst window spends all of B
    # the normalisation's cyclic window norms agree with the brute force
    assert window_norms(att.unit_norms, H, P_ORDER[pt]).max() == pytest.approx(1.0)


@pytest.mark.parametrize("start_step", [0, 3])
def test_executed_deltas_fit_every_window_in_a_real_multidim_env(tiny_models, start_step):
    victim = load_agent(tiny_models("ppo", "Hopper-v5"))
    rng = np.random.default_rng(0)
    B, H = 0.5, 5
    att = UniversalAttack(budget=B, horizon=H, pattern=rng.normal(size=(3, 3)), start_step=start_step)
    res = evaluate(victim, "Hopper-v5", att, episodes=3, seed=0, max_steps=40, trace=True)
    by_ep = {}
    for row in res.traces:
        by_ep.setdefault(row["episode"], []).append(row["delta"])
    for deltas in by_ep.values():
        deltas = np.array(deltas)
        assert not deltas[:start_step].any()
        live = deltas[start_step:]
        # state independence: the executed δ's are the pattern, cycled from start_step
        assert np.allclose(live, np.tile(att.pattern, (len(live) // 3 + 1, 1))[:len(live)], rtol=0, atol=1e-12)
        norms = np.linalg.norm(deltas, axis=-1)
        assert _all_windows(norms, H, 2.0).max() <= B * (1 + 1e-12)
    assert max(r["max_window_norm"] for r in res.records) <= B * (1 + 1e-12)


def test_zero_budget_is_nominal_and_make_attack(tiny_models):
    victim = load_agent(tiny_models("ppo", "Hopper-v5"))
    nominal = evaluate(victim, "Hopper-v5", None, episodes=2, seed=1, max_steps=30)
    zero = evaluate(victim, "Hopper-v5", make_attack("universal", budget=0.0, horizon=5, pattern=[[1, 0, 0]]),
                    episodes=2, seed=1, max_steps=30)
    assert np.array_equal(nominal.returns, zero.returns)


def test_bad_patterns_raise():
    with pytest.raises(ValueError, match="NaN or inf"):
        UniversalAttack(budget=1.0, pattern=[[np.nan, 0.0]])
    with pytest.raises(ValueError, match=r"shape \(P, d\)"):
        UniversalAttack(budget=1.0, pattern=np.zeros((2, 2, 2)))
    att = UniversalAttack(budget=1.0, pattern=[[1.0, 0.0]])
    import gymnasium as gym

    with pytest.raises(ValueError, match="2 action dimensions, the env has 3"):
        att.reset(2, gym.spaces.Box(-1, 1, (3,)))
    assert not unit_pattern([[0.0, 0.0]], 5, 2.0, 2.0).any()
    with pytest.raises(ValueError, match="needs a pattern"):
        make_attack("universal", budget=1.0, horizon=5)


def test_fit_picks_the_best_candidate_on_disjoint_fit_seeds_and_reproduces(tiny_models):
    from robust_rl.eval.evaluate import episode_seeds
    from robust_rl.eval.universal_fit import fit_seed_list, fit_universal

    victim = load_agent(tiny_models("ppo", "Pendulum-v1"))
    kw = dict(budget=1.0, horizon=4, population=4, iterations=1, fit_episodes=2, fit_max_steps=25, eval_seed=7)
    att = fit_universal(victim, "Pendulum-v1", **kw)
    fit = att.config()["fit"]
    assert fit["fit_seeds"] == fit_seed_list(0, 2)
    assert not set(fit["fit_seeds"]) & set(episode_seeds(7, 1000))
    # the first generation holds +e and -e (d = 1): brute force both on the fit seeds; the fit keeps the better
    scores = {}
    for sign in (1.0, -1.0):
        cand = UniversalAttack(budget=1.0, horizon=4, pattern=[[sign]])
        from robust_rl.eval.episodes import run_episodes
        from robust_rl.eval.universal_fit import _envs

        envs = _envs("Pendulum-v1", 2, None)
        res = run_episodes(victim, "Pendulum-v1", cand, envs, fit["fit_seeds"], seed=0, deterministic=True,
                           max_steps=25)
        scores[sign] = res.mean_return
    assert fit["best_fit_return"] <= min(scores.values()) + 1e-9
    assert att.unit[0, 0] == pytest.approx(1 / 2.0)  # |δ| = B / sqrt(H) for a constant δ
    again = fit_universal(victim, "Pendulum-v1", **kw)
    assert np.array_equal(again.unit, att.unit) and again.fit["history"] == fit["history"]
