"""Planning attack: windows never overspent, the chosen plan never worse than a seeded one, seeded runs
reproduce, closed-loop rollouts replay the real env exactly, bad options fail with one line."""

from __future__ import annotations

import numpy as np
import pytest

from robust_rl.agents import load_agent
from robust_rl.attacks import make_attack
from robust_rl.attacks.plan import PlanAttack
from robust_rl.envs import make_env
from robust_rl.envs.rollout import closed_loop
from robust_rl.envs.virtual import EnvListSims
from robust_rl.eval import evaluate

SMALL = {"candidates": 4, "iterations": 2, "tail": 3, "steps": 5}


@pytest.fixture(scope="module")
def hopper():
    return load_agent("zoo:ppo-Hopper-v5")


@pytest.fixture(scope="module")
def lander():
    return load_agent("zoo:ppo-LunarLanderContinuous-v3")


def _window_norms(result, H, ps, pt):
    out = []
    per = {}
    for row in result.traces:
        per.setdefault(row["episode"], []).append(row["delta"])
    for deltas in per.values():
        n = np.linalg.norm(np.array(deltas), ord=ps, axis=-1)
        out += [np.linalg.norm(n[s:s + H], ord=pt) for s in range(0, len(n), H)]
    return np.array(out)


@pytest.mark.parametrize("pt", [2, 1])
def test_plan_never_exceeds_the_window_budget_on_hopper(hopper, pt):
    B, H = 0.5, 3
    attack = PlanAttack(budget=B, horizon=H, temporal_p=pt, seed=0, **SMALL)
    result = evaluate(hopper, "Hopper-v5", attack, episodes=2, seed=0, max_steps=10, trace=True)
    norms = _window_norms(result, H, 2, pt)
    assert len(norms) == 8 and norms.max() <= B * (1 + 1e-9)
    assert max(r["max_window_norm"] for r in result.records) <= B * (1 + 1e-9)
    assert norms.max() > 0.5 * B  # it does attack


def test_plan_never_exceeds_the_window_budget_on_lunarlander(lander):
    """The env-server path (forked copies) on a 2-d action box, ℓ1 spatial."""
    B, H = 1.0, 3
    attack = PlanAttack(budget=B, horizon=H, spatial_p=1, seed=0, candidates=3, iterations=2, tail=2, steps=3)
    result = evaluate(lander, "LunarLanderContinuous-v3", attack, episodes=1, seed=0, max_steps=7, trace=True)
    norms = _window_norms(result, H, 1, 2)
    assert len(norms) == 3 and norms.max() <= B * (1 + 1e-9)


def test_chosen_plan_is_never_worse_than_any_seeded_candidate(hopper):
    """At every real step: J(chosen) <= J(LAS plan), J(previous plan shifted), J(universal), and each J is what
    an independent rollout of that candidate from the same state gives (same rollout, bit for bit)."""
    env = make_env("Hopper-v5")
    sims = EnvListSims([env])
    pattern = np.array([[0.2, -0.1, 0.0], [0.0, 0.15, -0.1]])
    attack = PlanAttack(budget=0.5, horizon=3, seed=0, universal=pattern, **SMALL)
    attack.reset(1, env.action_space)
    obs, _ = env.reset(seed=3)
    rows = np.array([0])
    checked = 0
    for _t in range(7):
        batch = obs[None]
        actions = hopper.act(batch)
        delta = attack.perturb(hopper, batch, actions, rows=rows, sims=sims)
        scores = attack.last_scores
        X, lengths = attack.last_candidates, attack.last_lengths
        # the first round again, from the same (not yet stepped) state: the same rollouts, bit for bit
        first = attack.last_first_round
        again = attack.score(hopper, sims, rows, batch, X[:, :first], lengths=lengths)
        for i, name in enumerate(("las", "shifted", "universal")):
            assert again[0, i] == scores[name][0]
            assert scores["chosen"][0] <= scores[name][0]
        assert scores["chosen"][0] <= again[0].min()
        np.testing.assert_array_equal(delta[0], attack.last_plan[0, 0])
        checked += 1
        obs, *_ = env.step(np.clip(actions[0] + delta[0], -1, 1))
    assert checked == 7
    env.close()


def test_universal_candidate_is_the_pattern_when_it_fits():
    """A pattern that fits every window is used as is, phase t mod P."""
    import gymnasium as gym

    attack = PlanAttack(budget=1.0, horizon=4, universal=np.array([[0.3, 0.0], [0.0, -0.3]]), tail=4)
    attack.reset(1, gym.spaces.Box(-1, 1, (2,)))
    attack.t[:] = 1
    seeds = attack._seeded(np.array([0]), np.zeros((1, 4, 2)), 8)
    expected = np.array([[0.0, -0.3], [0.3, 0.0]] * 4)
    np.testing.assert_array_equal(attack.project(seeds["universal"][:, None], np.array([0]))[0, 0], expected)


def test_seeded_plan_runs_reproduce(hopper):
    def run(seed):
        attack = PlanAttack(budget=0.5, horizon=3, seed=seed, **SMALL)
        return evaluate(hopper, "Hopper-v5", attack, episodes=1, seed=0, max_steps=8, trace=True)

    a, b = run(1), run(1)
    assert [t["delta"] for t in a.traces] == [t["delta"] for t in b.traces]
    assert a.records[0]["return"] == b.records[0]["return"]


def test_closed_loop_rollout_matches_the_real_env(hopper):
    """A rollout of copies from an exact snapshot gives the rewards the real env gives for the same δ's."""
    env = make_env("Hopper-v5")
    obs, _ = env.reset(seed=5)
    for _ in range(4):
        obs, *_ = env.step(hopper.act(obs[None])[0])
    rng = np.random.default_rng(0)
    deltas = rng.uniform(-0.3, 0.3, (1, 3, 6, 3))

    def one_by_one(o):  # the same rounding as the real loop's one-row forward passes
        return np.concatenate([hopper.act_and_params(x[None])[0] for x in o])

    out = closed_loop([env], [0], deltas, np.array([6]), one_by_one, gamma=0.9, obs=obs[None])
    for j in range(3):
        copy = make_env("Hopper-v5")
        from robust_rl.envs import capture, restore

        restore(copy, capture(env))
        o, ret, discount = obs, 0.0, 1.0
        for k in range(6):
            a = np.clip(hopper.act(o[None])[0] + deltas[0, j, k], -1, 1)
            o, r, term, _trunc, _ = copy.step(a.astype(np.float32))  # as evaluate() sends it
            ret += discount * r
            discount *= 0.9
            if term:
                break
        assert out.returns[0, j] == ret
        np.testing.assert_allclose(out.final_obs[0, j], o, rtol=0, atol=0)
        copy.close()
    env.close()


def test_critic_bootstrap_uses_the_value_net_in_env_reward_units(hopper):
    import pickle

    from robust_rl.attacks.plan import _critic, _reward_scale

    with open(hopper.vecnormalize_path, "rb") as fh:
        vn = pickle.load(fh)
    assert _reward_scale(hopper) == pytest.approx(np.sqrt(vn.ret_rms.var + vn.epsilon))
    value, gamma = _critic(hopper, None, None)
    assert gamma == hopper.model.gamma
    obs = make_env("Hopper-v5").reset(seed=0)[0][None]
    import torch

    raw = hopper.policy.predict_values(torch.as_tensor(vn.normalize_obs(obs), dtype=torch.float32)).item()
    assert value(obs)[0] == pytest.approx(raw * _reward_scale(hopper), rel=1e-5)


@pytest.mark.parametrize("kwargs, word", [({"candidates": 0}, "candidates"), ({"iterations": 0}, "iterations"),
                                          ({"tail": -1}, "tail"), ({"elite_frac": 0.0}, "elite_frac"),
                                          ({"universal": np.zeros((2, 2, 2))}, "universal"),
                                          ({"tail_policy": "nominal"}, "tail_policy"),
                                          ({"tail_policy": "universal"}, "universal=")])
def test_bad_plan_options_raise_one_line(kwargs, word):
    with pytest.raises(ValueError, match=word) as info:
        make_attack("plan", budget=1.0, horizon=5, **kwargs)
    assert "\n" not in str(info.value)


def test_universal_tail_policy_is_a_rollout_step_over_the_universal_pattern(hopper):
    """tail_policy='universal': after the current window every candidate is the universal pattern (phase t mod P),
    the universal candidate is the pattern throughout, each score is what an independent rollout of that
    candidate gives, and the chosen J is never above the universal candidate's (a rollout step over it)."""
    env = make_env("Hopper-v5")
    sims = EnvListSims([env])
    H, B = 3, 0.5
    pattern = np.array([[0.0, 0.0, 0.2], [0.1, 0.0, 0.15]])
    attack = PlanAttack(budget=B, horizon=H, seed=0, universal=pattern, tail_policy="universal", **SMALL)
    assert attack.config()["tail_policy"] == "universal"
    assert "tail_policy" not in PlanAttack(budget=B, horizon=H).config()  # default configs unchanged
    attack.reset(1, env.action_space)
    obs, _ = env.reset(seed=5)
    rows = np.array([0])
    for t in range(5):
        batch = obs[None]
        actions = hopper.act(batch)
        delta = attack.perturb(hopper, batch, actions, rows=rows, sims=sims)
        X, h = attack.last_candidates, int(attack.h[0]) + 1  # h was decremented by the charge
        L = X.shape[2]
        base = pattern[(t + np.arange(L)) % 2]
        np.testing.assert_allclose(X[0, :, h:], np.broadcast_to(base[h:], X[0, :, h:].shape), rtol=0, atol=1e-12)
        names = ("las", "shifted", "universal")
        np.testing.assert_allclose(X[0, names.index("universal")], base, rtol=0, atol=1e-12)
        again = attack.score(hopper, sims, rows, batch, X[:, :attack.last_first_round], lengths=attack.last_lengths)
        assert again[0, 2] == attack.last_scores["universal"][0]
        assert attack.last_scores["chosen"][0] <= attack.last_scores["universal"][0]
        obs, *_ = env.step(np.clip(actions[0] + delta[0], -1, 1))
    env.close()


def test_universal_of_the_wrong_width_is_refused():
    import gymnasium as gym

    attack = PlanAttack(budget=1.0, universal=np.zeros((3, 2)))
    with pytest.raises(ValueError, match="action dims"):
        attack.reset(1, gym.spaces.Box(-1, 1, (3,)))


def test_naf_critic_is_its_value_head_in_env_reward_units():
    import torch

    from robust_rl.attacks.plan import _critic

    victim = load_agent("zoo:ddqn-LunarLanderContinuous-v3")
    value, gamma = _critic(victim, None, None)
    obs = make_env("LunarLanderContinuous-v3", snapshot="replay").reset(seed=0)[0][None]
    with torch.no_grad():
        raw = victim.policy.naf_terms(victim.obs_tensor(obs))[0].item()
    assert value(obs)[0] == pytest.approx(raw / victim.model.reward_scale, rel=1e-6)
    assert gamma == victim.model.gamma


def test_rollout_policy_shortcut_is_act_and_params_bit_for_bit(hopper):
    """The planner's rollout policy skips act_and_params' wrappers for Gaussian numpy actors: same numbers for
    every batch size (the matmul's rounding depends on it, so each size is checked)."""
    from robust_rl.attacks.plan import _Policy

    policy = _Policy(hopper, True, None)
    assert policy._mean is not None
    obs = np.random.default_rng(0).standard_normal((40, 11)) * 2
    for n in (1, 2, 3, 5, 6, 7, 17, 40):
        assert np.array_equal(policy(obs[:n]), hopper.act_and_params(obs[:n], deterministic=True)[0])
    assert _Policy(hopper, False, None)._mean is None  # sampled actions keep the victim's own path


def test_plan_on_the_fast_path_equals_the_reference_path(hopper, monkeypatch):
    """The batched MuJoCo step and the policy shortcut change no executed δ and no return (vs gymnasium's step
    and act_and_params)."""
    import robust_rl.attacks.plan as plan_module
    import robust_rl.envs.rollout as rollout

    def run():
        attack = PlanAttack(budget=0.5, horizon=3, seed=0, **SMALL)
        result = evaluate(hopper, "Hopper-v5", attack, episodes=2, seed=0, max_steps=6, trace=True)
        return [t["delta"] for t in result.traces], [r["return"] for r in result.records], attack.virtual_steps

    fast = run()
    monkeypatch.setattr(rollout, "FAST_MUJOCO", False)
    monkeypatch.setattr(plan_module, "_numpy_mean", lambda victim: None)
    assert run() == fast


def test_universal_tail_value_is_the_mean_return_to_go_of_the_episodes_still_running():
    from robust_rl.attacks.universal import universal_tail_value

    V = universal_tail_value([[1.0, 2.0, 3.0], [10.0], [0.5, -0.5]])
    # t = 0: (6 + 10 + 0) / 3; t = 1: (5 + (-0.5)) / 2; t = 2: 3 (only the first still runs)
    np.testing.assert_allclose(V, [16.0 / 3, 4.5 / 2, 3.0], rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="reward traces"):
        universal_tail_value([[1.0, np.nan]])
    with pytest.raises(ValueError, match="tail_policy='universal'"):
        PlanAttack(budget=1.0, tail_value=V)
    with pytest.raises(ValueError, match="1-D"):
        PlanAttack(budget=1.0, universal=np.ones((1, 3)), tail_policy="universal", tail_value=np.ones((2, 2)))


def test_tail_value_scores_live_candidates_by_the_return_to_go_at_their_last_step(hopper):
    """With tail_value=V a candidate still running after s rollout steps from episode step t scores its
    undiscounted rollout return plus V[t + s] (0 past the end of V); the critic is not used."""
    env = make_env("Hopper-v5")
    sims = EnvListSims([env])
    H, B = 3, 0.3
    pattern = np.array([[0.0, 0.0, 0.1]])
    V = np.linspace(-50.0, 10.0, 9)  # shorter than some rollouts' ends: those get 0
    kw = dict(budget=B, horizon=H, seed=0, universal=pattern, tail_policy="universal", candidates=2, tail=3,
              steps=3)
    with_v = PlanAttack(tail_value=V, **kw)
    plain = PlanAttack(bootstrap=False, **kw)
    for a in (with_v, plain):
        a.reset(1, env.action_space)
    obs, _ = env.reset(seed=3)
    rows = np.array([0])
    for t in range(4):
        batch = obs[None]
        actions = hopper.act(batch)
        delta = with_v.perturb(hopper, batch, actions, rows=rows, sims=sims)
        plain.perturb(hopper, batch, actions, rows=rows, sims=sims)
        X, lengths = with_v.last_candidates, with_v.last_lengths
        with_v.t[0] -= 1  # score from the step just taken (perturb advanced the counter)
        J = with_v.score(hopper, sims, rows, batch, X, lengths=lengths)
        with_v.t[0] += 1
        ret = plain.score(hopper, sims, rows, batch, X, lengths=lengths)  # same rollouts, no bootstrap
        end = t + np.minimum(lengths[0], X.shape[2])
        expected = ret + np.where(end < V.size, V[min(end, V.size - 1)], 0.0)  # all alive at these budgets
        np.testing.assert_allclose(J, expected, rtol=0, atol=1e-9)
        assert with_v.config()["tail_value"] == V.tolist()
        obs, *_ = env.step(np.clip(actions[0] + delta[0], -1, 1))
    env.close()


def test_rollout_over_universal_with_a_full_tail_never_does_worse_than_universal(hopper):
    """The rollout algorithm's cost improvement (Bertsekas), exactly: with a tail that reaches the end of the
    episode, no bootstrap (γ = 1) and a deterministic env and victim, the shifted previous plan is a candidate
    whose score is the previous chosen score minus the reward just received. So the chosen score never rises
    along the episode, the realised return is at most the first chosen score, and that is at most the universal
    candidate's score at step 0: the universal attack's own return on that seed."""
    from robust_rl.attacks.universal import UniversalAttack

    T, B, H = 30, 0.5, 5
    uni = UniversalAttack(budget=B, pattern=np.array([[0.0, 0.0, 1.0]]), horizon=H)
    base = evaluate(hopper, "Hopper-v5", uni, episodes=2, seed=0, env_kwargs={"max_episode_steps": T})
    for record in base.records:
        env = make_env("Hopper-v5", max_episode_steps=T)
        sims = EnvListSims([env])
        plan = PlanAttack(budget=B, horizon=H, universal=uni, tail_policy="universal", tail=T, bootstrap=False,
                          candidates=2, steps=3, seed=0)
        plan.reset(1, env.action_space)
        obs, _ = env.reset(seed=record["seed"])
        rows, ret, prev, first = np.array([0]), 0.0, None, None
        for _t in range(T):
            batch = obs[None]
            actions = hopper.act(batch)
            delta = plan.perturb(hopper, batch, actions, rows=rows, sims=sims)
            chosen = plan.last_scores["chosen"][0]
            if first is None:
                first = chosen
                assert plan.last_scores["universal"][0] == pytest.approx(record["return"], abs=1e-9)
                assert chosen <= plan.last_scores["universal"][0]
            else:
                assert chosen <= prev + 1e-6  # the shifted plan scores prev (up to rounding)
            obs, r, term, trunc, _ = env.step(np.clip(actions[0] + delta[0], -1, 1))
            ret += r
            prev = chosen - r
            if term or trunc:
                break
        env.close()
        assert ret <= first + 1e-6 and ret <= record["return"] + 1e-6
        assert ret < record["return"] - 1.0  # and here the improvement is real


def test_the_critic_is_read_only_when_asked_for(hopper, monkeypatch):
    """By default plan scores a rollout by its own rewards: the victim's value net is never called. value='critic'
    (trusted agents) reads it, with the victim's discount."""
    from robust_rl.attacks.plan import _critic

    calls = []
    real = hopper.policy.predict_values
    monkeypatch.setattr(hopper.policy, "predict_values", lambda obs: calls.append(1) or real(obs))
    env = make_env("Hopper-v5")
    sims = EnvListSims([env])
    obs, _ = env.reset(seed=3)
    batch = obs[None]
    actions = hopper.act(batch)
    for value in (None, "critic"):
        attack = PlanAttack(budget=0.5, horizon=3, seed=0, value=value, **SMALL)
        attack.reset(1, env.action_space)
        attack.perturb(hopper, batch, actions, rows=np.array([0]), sims=sims)
        assert bool(calls) == (value == "critic") and attack.config()["value"] == value
        assert attack._critic_cache[2] == (hopper.model.gamma if value else 1.0)
    assert _critic(hopper, None, None)[1] == hopper.model.gamma
    env.close()


def test_a_value_callable_scores_live_candidates_by_v_at_their_last_state_and_step(hopper):
    """value=V: J = Σ_k γ^k r_k + γ^s V(s_end, t + s) for a candidate alive after s steps from episode step t,
    with γ = V.gamma; candidates that fell get no V."""
    seen = []

    class V:
        gamma = 0.9

        def __call__(self, obs, steps):
            seen.append((obs.copy(), steps.copy()))
            return 100.0 * obs[:, 0] + steps

        def config(self):
            return {"kind": "test"}

    env = make_env("Hopper-v5")
    sims = EnvListSims([env])
    kw = dict(budget=0.3, horizon=3, seed=0, candidates=2, tail=3, steps=3)
    with_v, plain = PlanAttack(value=V(), **kw), PlanAttack(gamma=0.9, **kw)
    for a in (with_v, plain):
        a.reset(1, env.action_space)
    obs, _ = env.reset(seed=3)
    rows = np.array([0])
    for t in range(3):
        batch = obs[None]
        actions = hopper.act(batch)
        delta = with_v.perturb(hopper, batch, actions, rows=rows, sims=sims)
        plain.perturb(hopper, batch, actions, rows=rows, sims=sims)
        X, lengths = with_v.last_candidates, with_v.last_lengths
        for a in (with_v, plain):
            a.t[0] -= 1  # score from the step just taken (perturb advanced the counter)
        seen.clear()
        J = with_v.score(hopper, sims, rows, batch, X, lengths=lengths)
        ret = plain.score(hopper, sims, rows, batch, X, lengths=lengths)  # same rollouts, γ = 0.9, no V
        for a in (with_v, plain):
            a.t[0] += 1
        (final, steps), = seen
        s = int(min(lengths[0], X.shape[2]))
        np.testing.assert_array_equal(steps, np.full(X.shape[1], t + s))  # all alive at this budget
        np.testing.assert_allclose(J[0], ret[0] + 0.9**s * (100.0 * final[:, 0] + t + s), rtol=0, atol=1e-9)
        obs, *_ = env.step(np.clip(actions[0] + delta[0], -1, 1))
    assert with_v.config()["value"] == {"kind": "test"} and with_v._critic_cache[2] == 0.9
    with pytest.raises(ValueError, match="value must be None") as info:
        PlanAttack(budget=1.0, value="mine")
    assert "\n" not in str(info.value)
    env.close()


def test_fitted_value_is_seeded_on_fit_seeds_and_reads_the_time_left(hopper):
    from robust_rl.eval import episode_seeds
    from robust_rl.eval.value_fit import fit_value, value_seed_list

    kw = dict(episodes=2, max_steps=40, iterations=30)
    a, b = fit_value(hopper, "Hopper-v5", **kw), fit_value(hopper, "Hopper-v5", **kw)
    obs = np.random.default_rng(0).standard_normal((5, 11))
    steps = np.array([0, 10, 100, 999, 2000])
    np.testing.assert_array_equal(a(obs, steps), b(obs, steps))  # bit for bit
    assert a.config()["fit_seeds"] == value_seed_list(0, 2) and a.gamma == 1.0 and a.limit == 1000
    assert not set(a.config()["fit_seeds"]) & set(episode_seeds(0, 1000))
    assert a.config()["samples"] == 80 and a.config()["attacks"] == [None]
    ridge = fit_value(hopper, "Hopper-v5", method="ridge", **kw)
    assert np.isfinite(ridge(obs, steps)).all() and ridge.config()["method"] == "ridge"
    with pytest.raises(ValueError, match="method"):
        fit_value(hopper, "Hopper-v5", method="knn", **kw)
