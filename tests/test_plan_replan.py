"""Planner replanning every k steps, its warm starts, and LAS's warm start: the defaults reproduce the numbers of
the code before these options bit for bit, every executed δ keeps every window's budget, the warm-start candidate
is feasible in the window it is scored in, and bad options fail with one line."""

from __future__ import annotations

import hashlib
import math

import numpy as np
import pytest

from robust_rl.agents import load_agent
from robust_rl.attacks.las import LAS
from robust_rl.attacks.plan import PlanAttack
from robust_rl.envs import make_env
from robust_rl.envs.virtual import EnvListSims
from robust_rl.eval import evaluate

PATTERN = np.array([[0.2, -0.1, 0.0], [0.0, 0.15, -0.1]])


@pytest.fixture(scope="module")
def hopper():
    return load_agent("zoo:ppo-Hopper-v5")


@pytest.fixture(scope="module")
def lander():
    return load_agent("zoo:ppo-LunarLanderContinuous-v3")


def _digest(result):
    d = np.array([t["delta"] for t in result.traces], dtype=np.float64)
    return hashlib.sha256(d.tobytes()).hexdigest()[:16], [r["return"] for r in result.records]


# Digests of the executed δ's (sha256 of the float64 trace) and the returns, recorded with the code of commit
# 80285c9, before replan_every / warm_mean / warm_start existed. Each case runs with the new options at their
# defaults, once left out and once passed explicitly.
PRE_CHANGE = {
    "hopper_plan": ("hopper", "Hopper-v5", PlanAttack, dict(budget=0.5, horizon=3, seed=0, candidates=4, iterations=2,
                                                            tail=3, steps=5, universal=PATTERN), 2, 12,
                    "8eb4b7ea3e227da4", [15.1544342661423, 15.24164281012807]),
    "hopper_plan_linf_l1": ("hopper", "Hopper-v5", PlanAttack, dict(budget=0.5, horizon=4, spatial_p="inf",
                                                                    temporal_p=1, seed=1, candidates=3, iterations=2,
                                                                    tail=4, steps=5), 1, 12,
                            "2b8e940272c39d0f", [15.260460880001158]),
    "lander_plan": ("lander", "LunarLanderContinuous-v3", PlanAttack, dict(budget=1.0, horizon=3, spatial_p=1, seed=0,
                                                                           candidates=3, iterations=2, tail=2, steps=3),
                    1, 10, "33b2144a1cda1af0", [12.893106884230486]),
    "hopper_las": ("hopper", "Hopper-v5", LAS, dict(budget=0.5, horizon=3, seed=0, steps=5), 2, 15,
                   "7a1fb50e7775bef9", [21.170058020657798, 21.197731578649584]),
    "lander_las": ("lander", "LunarLanderContinuous-v3", LAS, dict(budget=1.0, horizon=5, spatial_p=1, seed=0), 1, 20,
                   "3a7291f68fe49db3", [26.46764699619155]),
}


@pytest.mark.parametrize("case", sorted(PRE_CHANGE))
def test_defaults_reproduce_the_pre_change_numbers_bit_for_bit(case, request):
    agent, env_id, cls, opts, episodes, max_steps, digest, returns = PRE_CHANGE[case]
    victim = request.getfixturevalue(agent)
    explicit = {"replan_every": 1, "warm_mean": False} if cls is PlanAttack else {"warm_start": False}
    for extra in ({}, explicit):
        attack = cls(**opts, **extra)
        result = evaluate(victim, env_id, attack, episodes=episodes, seed=0, max_steps=max_steps, trace=True)
        assert _digest(result) == (digest, returns)
        assert "replan_every" not in attack.config() and "warm_mean" not in attack.config()
        assert "warm_start" not in attack.config()


def _blocks_ok(X, h, rem, B, H, ps, pt, tol=1e-9):
    """Brute force: X (L, d) starts with the h steps left in a window of remaining budget rem, then full windows
    of H steps with budget B (a last one possibly cut short)."""
    n = np.linalg.norm(X, ord=ps, axis=-1)
    ok = np.linalg.norm(n[:h], ord=pt) <= rem + tol
    for s in range(h, len(n), H):
        ok &= np.linalg.norm(n[s:s + H], ord=pt) <= B + tol
    return bool(ok)


def _window_norms(deltas, H, ps, pt):
    n = np.linalg.norm(np.asarray(deltas), ord=ps, axis=-1)
    return np.array([np.linalg.norm(n[s:s + H], ord=pt) for s in range(0, len(n), H)])


@pytest.mark.parametrize("k", [2, 3, 5])
@pytest.mark.parametrize("ps,pt", [(2, 2), (1, 2), ("inf", 1)])
def test_delta_executed_between_replans_never_breaks_a_window(hopper, k, ps, pt):
    """A whole episode (large enough a budget that Hopper falls well before 1000 steps): every window's mixed
    norm of the executed δ's is at most B, the stored plan is followed unchanged between replans (the window check
    never clips it), and the planner plans once every k steps."""
    B, H = 1.5, 5
    attack = PlanAttack(budget=B, horizon=H, spatial_p=ps, temporal_p=pt, seed=0, candidates=3, tail=4, steps=3,
                        replan_every=k)
    result = evaluate(hopper, "Hopper-v5", attack, episodes=1, seed=0, trace=True)
    deltas = [t["delta"] for t in result.traces]
    n_steps = len(deltas)
    assert 2 * H < n_steps < 1000  # a full episode, ended by a fall
    p_s = math.inf if ps == "inf" else ps
    norms = _window_norms(deltas, H, p_s, pt)
    assert norms.max() <= B + 1e-9
    assert norms.max() > 0.5 * B  # it does attack
    assert result.records[0]["max_window_norm"] <= B + 1e-9
    counts = attack.step_counts
    assert counts["clipped"] == 0
    assert counts["real_steps"] == n_steps
    assert counts["replans"] == math.ceil(n_steps / k)  # tail 4 >= k - 1: a plan never runs out before k steps


def test_stored_plan_is_what_is_executed_until_the_next_replan(hopper):
    """Step by step: the δ of a step that does not replan is the stored plan's entry for that step; the
    planner's candidates are scored only at steps 0, k, 2k, ..."""
    env = make_env("Hopper-v5")
    sims = EnvListSims([env])
    k, H = 3, 4
    attack = PlanAttack(budget=0.6, horizon=H, seed=0, candidates=3, tail=3, steps=3, replan_every=k)
    attack.reset(1, env.action_space)
    obs, _ = env.reset(seed=2)
    rows = np.array([0])
    plan, made = None, None
    for t in range(13):
        replans = attack.step_counts["replans"]
        actions = hopper.act(obs[None])
        delta = attack.perturb(hopper, obs[None], actions, rows=rows, sims=sims)
        if t % k == 0:
            assert attack.step_counts["replans"] == replans + 1
            plan, made = attack._prev[0].copy(), t
            np.testing.assert_array_equal(delta[0], plan[0])
        else:
            assert attack.step_counts["replans"] == replans
            # (up to rounding: the window's ℓ2 charge, sqrt(R² − u²), can leave the remaining budget a few ulps
            # below the plan's, and the projection onto it then scales δ by 1 − O(1e-16))
            np.testing.assert_allclose(delta[0], plan[t - made], rtol=1e-12, atol=1e-15)
        obs, _r, term, trunc, _ = env.step(np.clip(actions[0] + delta[0], -1, 1))
        assert not (term or trunc)
    env.close()


@pytest.mark.parametrize("k", [1, 2])
def test_warm_start_candidate_is_feasible_in_the_window_it_is_scored_in(hopper, k):
    """At every replan the shifted previous plan, as scored, fits the current window's remaining budget and B in
    every later window (checked by brute force from the window state before the step); and when the stored plan
    no longer fits (scaled up 10x here), the scored candidate is its projection, not the plan itself."""
    env = make_env("Hopper-v5")
    sims = EnvListSims([env])
    B, H = 0.5, 3
    attack = PlanAttack(budget=B, horizon=H, seed=0, candidates=4, iterations=2, tail=4, steps=3, replan_every=k,
                        warm_mean=True)
    attack.reset(1, env.action_space)
    obs, _ = env.reset(seed=4)
    rows = np.array([0])
    col = list(attack.last_scores or ("las", "shifted")).index("shifted")
    checked = tampered = 0
    for t in range(12):
        h = H if attack.h[0] <= 0 else int(attack.h[0])
        rem = B if attack.h[0] <= 0 else float(attack.remaining[0])
        replans = attack.step_counts["replans"]
        if t == 7 and k == 1:  # a stored plan that no longer fits the window
            attack._prev[0] = attack._prev[0] * 10.0
            raw = attack._seeded(rows, np.zeros((1, h, 3)), h + attack.tail)["shifted"]
            assert not _blocks_ok(raw[0], h, rem, B, H, 2, 2)
            tampered = 1
        actions = hopper.act(obs[None])
        delta = attack.perturb(hopper, obs[None], actions, rows=rows, sims=sims)
        if attack.step_counts["replans"] > replans:
            shifted = attack.last_candidates[0, col]
            assert shifted.shape[0] == h + attack.tail
            assert _blocks_ok(shifted, h, rem, B, H, 2, 2)
            if t == 7 and k == 1:
                assert not np.allclose(shifted, raw[0])
            checked += 1
        obs, *_ = env.step(np.clip(actions[0] + delta[0], -1, 1))
    assert checked == (12 if k == 1 else 6) and tampered == (k == 1)
    env.close()


class _ZeroRefit:
    """The attack's generator, except that the CEM refit's normal draws (of ``refit_shape``) are zeros."""

    def __init__(self, rng, refit_shape):
        self.rng, self.refit_shape, self.replaced = rng, refit_shape, 0

    def standard_normal(self, size=None):
        if size == self.refit_shape:
            self.replaced += 1
            return np.zeros(size)
        return self.rng.standard_normal(size)

    def __getattr__(self, name):
        return getattr(self.rng, name)


def test_warm_mean_centres_the_first_refit_on_the_shifted_plan(hopper):
    """With warm_mean, the first CEM refit draws around the (projected) shifted previous plan: the attack's normal
    draws replaced by zeros leave exactly that plan (projection of a feasible plan is itself); without it, the
    elite mean."""
    env = make_env("Hopper-v5")
    sims = EnvListSims([env])
    obs, _ = env.reset(seed=1)
    results = {}
    for warm in (False, True):
        env.reset(seed=1)
        attack = PlanAttack(budget=0.5, horizon=3, seed=0, candidates=3, iterations=2, tail=3, steps=3,
                            warm_mean=warm)
        attack.reset(1, env.action_space)
        o = obs
        for t in range(3):
            actions = hopper.act(o[None])
            if t == 2:
                attack.rng = _ZeroRefit(attack.rng, refit_shape=(1, 3, int(attack.h[0]) + attack.tail, 3))
            delta = attack.perturb(hopper, o[None], actions, rows=np.array([0]), sims=sims)
            if t == 2:
                assert attack.rng.replaced == 1
                X = attack.last_candidates[0]
                first = attack.last_first_round
                results[warm] = (X[1], X[first:])
            o, *_ = env.step(np.clip(actions[0] + delta[0], -1, 1))
    shifted, refit = results[True]
    np.testing.assert_allclose(refit, np.broadcast_to(shifted, refit.shape), atol=1e-12)
    shifted_off, refit_off = results[False]
    assert not np.allclose(refit_off, np.broadcast_to(shifted_off, refit_off.shape))
    env.close()


def test_step_counts_add_up_to_the_virtual_steps(hopper):
    attack = PlanAttack(budget=0.5, horizon=3, seed=0, candidates=3, iterations=2, tail=3, steps=3, replan_every=2,
                        universal=PATTERN)
    result = evaluate(hopper, "Hopper-v5", attack, episodes=1, seed=0, max_steps=9)
    c = attack.step_counts
    assert c["las"] + c["window"] + c["tail"] == result.config["virtual_steps"] == attack.virtual_steps
    assert c["seeded"] + c["random"] + c["cem"] == c["window"] + c["tail"]
    assert (c["real_steps"], c["replans"]) == (9, 5)
    # nobody falls in 9 steps at this budget: every candidate runs its full h + tail steps
    # first rounds: 3 seeds + 3 random; one refit of 3; h at the replans (steps 0, 2, 4, 6, 8) = 3, 1, 2, 3, 1
    hs = [3, 1, 2, 3, 1]
    assert c["window"] == 9 * sum(hs) and c["tail"] == 9 * 3 * 5
    assert c["seeded"] == sum(3 * (h + 3) for h in hs) and c["cem"] == c["random"]
    assert c["las"] == sum(h - 1 for h in hs)  # LAS's nominal look-ahead: h − 1 steps, only when replanning


def test_las_warm_start_begins_each_search_at_the_last_plan(hopper, monkeypatch):
    """The search at window position j starts from the last plan's δ for j: within a window, the previous step's
    plan shifted by one; at a window's start, the plans the previous window made for each position. The episode's
    first search starts at random, with the same draws as without warm_start; warm_steps is the number of
    gradient steps of a fully warm search."""
    import robust_rl.attacks.las as las_mod

    seen = []
    real = las_mod.descend

    def spy(f, start, **kw):
        seen.append((np.array(start), kw["steps"]))
        return real(f, start, **kw)

    monkeypatch.setattr(las_mod, "descend", spy)
    H = 3

    def run(**opts):
        seen.clear()
        env = make_env("Hopper-v5")
        sims = EnvListSims([env])
        attack = LAS(budget=0.5, horizon=H, seed=0, steps=6, **opts)
        attack.reset(1, env.action_space)
        obs, _ = env.reset(seed=0)
        plans, nominal = [], []
        for _t in range(7):
            actions = hopper.act(obs[None])
            delta = attack.perturb(hopper, obs[None], actions, rows=np.array([0]), sims=sims)
            plans.append(attack.last_plan[0].copy())
            nominal.append(np.asarray(actions[0], dtype=np.float64))
            obs, *_ = env.step(np.clip(actions[0] + delta[0], -1, 1))
        env.close()
        return list(seen), plans, nominal

    cold, cold_plans, _ = run()
    warm, plans, nominal = run(warm_start=True, warm_steps=2)
    assert [n for _, n in cold] == [6] * 7
    assert [n for _, n in warm] == [6, 2, 2, 2, 2, 2, 2]  # step 0 planned every position of the first window
    np.testing.assert_array_equal(warm[0][0], cold[0][0])
    np.testing.assert_array_equal(plans[0], cold_plans[0])
    starts = [s for s, _ in warm]
    # row 0 of each search is the real state, whose nominal action is the victim's action there
    assert starts[1].shape == (2, 3)  # positions 1, 2
    np.testing.assert_array_equal(starts[1][0], nominal[1] + plans[0][1])
    np.testing.assert_array_equal(starts[2][0], nominal[2] + plans[1][1])
    assert starts[3].shape == (3, 3)  # a new window: position 0 was last planned at step 0
    np.testing.assert_array_equal(starts[3][0], nominal[3] + plans[0][0])
    np.testing.assert_array_equal(starts[4][0], nominal[4] + plans[3][1])
    np.testing.assert_array_equal(starts[6][0], nominal[6] + plans[3][0])
    assert not np.array_equal(plans[1], cold_plans[1])


@pytest.mark.parametrize("value", [0, 6, -1, 2.0, True, "2", None])
def test_bad_replan_every_raises_one_line_naming_it(value):
    with pytest.raises(ValueError) as err:
        PlanAttack(budget=0.5, horizon=5, replan_every=value)
    message = str(err.value)
    assert "\n" not in message and "replan_every" in message and repr(value) in message


@pytest.mark.parametrize("kwargs,word", [({"warm_mean": "yes"}, "warm_mean"), ({"warm_start": 1}, "warm_start"),
                                         ({"warm_steps": 0}, "warm_steps")])
def test_bad_warm_options_raise_one_line(kwargs, word):
    with pytest.raises(ValueError) as err:
        PlanAttack(budget=0.5, **kwargs)
    assert "\n" not in str(err.value) and word in str(err.value)
