"""Plan under the other kinds: the takeover lookahead (PR-MDP, NR-MDP), the coupled planner, and the rollouts' mix
that both stand on. Known answers: brute force over exact copies, the takeover steps of the universal ā on the
same seed, the mix formula, and both coupled bounds at every executed step."""

from __future__ import annotations

import numpy as np
import pytest

from robust_rl.agents import load_agent
from robust_rl.attacks.base import apply
from robust_rl.attacks.coupled import feasible
from robust_rl.attacks.takeover import FixedAdversary, PRMDPAttack, fixed_candidates, mix
from robust_rl.attacks.takeover_plan import PlanNRMDPAttack, PlanPRMDPAttack
from robust_rl.attacks.threat import load_threat
from robust_rl.envs.rollout import closed_loop
from robust_rl.envs.virtual import EnvListSims
from robust_rl.eval.evaluate import evaluate
from robust_rl.eval.kind_search import build_kind_attack

ENV = "Hopper-v5"


@pytest.fixture(scope="module")
def victim():
    return load_agent("zoo:ppo-Hopper-v5")


def _policy(victim):
    return lambda obs: victim.act(obs, deterministic=True)


def _state(env):
    data = env.unwrapped.data
    return data.qpos.copy(), data.qvel.copy()


def _play(env, state, actions_then_policy, victim, steps):
    """Return of ``steps`` steps from ``state``: the first action given, then the victim's own."""
    env.unwrapped.set_state(*state)
    obs, total = None, 0.0
    for k in range(steps):
        a = actions_then_policy if k == 0 else victim.act(obs[None], deterministic=True)[0]
        a = np.clip(a, env.action_space.low, env.action_space.high).astype(env.action_space.dtype)
        obs, r, term, _, _ = env.unwrapped.step(a)
        total += float(r)
        if term:
            break
    return total


def test_the_rollout_mix_is_the_target_and_weight_zero_changes_nothing(victim):
    env = victim.make_env(ENV)
    obs, _ = env.reset(seed=5)
    L, d = 8, env.action_space.shape[0]
    zeros = np.zeros((1, 2, L, d))
    plain = closed_loop([env], [0], zeros, [L], _policy(victim), obs=obs[None])
    same = closed_loop([env], [0], zeros, [L], _policy(victim), obs=obs[None],
                       mix=(np.zeros((1, 2, L)), np.full((1, 2, L, d), 0.7)))
    assert np.array_equal(plain.returns, same.returns)
    target = np.array([[0.9, -1.0, 0.3], [-0.2, 0.5, 1.0]])
    taken = closed_loop([env], [0], zeros, [L], _policy(victim), obs=obs[None],
                        mix=(np.ones((1, 2, L)), np.broadcast_to(target[None, :, None, :], (1, 2, L, d))))
    state = _state(env)
    for j in range(2):  # brute force: the env itself, stepped with that ā every step
        env.unwrapped.set_state(*state)
        total = 0.0
        for _ in range(L):
            _, r, term, _, _ = env.unwrapped.step(target[j].astype(np.float32))
            total += float(r)
            if term:
                break
        assert taken.returns[0, j] == pytest.approx(total, abs=1e-9)
    env.close()


def test_the_takeover_plan_picks_the_brute_force_worst_candidate(victim):
    env = victim.make_env(ENV)
    obs, _ = env.reset(seed=9)
    for _ in range(20):  # somewhere into the episode
        obs, *_ = env.step(victim.act(obs[None])[0].astype(np.float32))
    a = victim.act(obs[None], deterministic=True)
    attack = PlanPRMDPAttack(alpha=1.0, tail=6, universal=None, seed=0)
    attack.reset(1, env.action_space)
    attack.perturb(victim, obs[None], a, rows=np.array([0]), sims=EnvListSims([env]))
    state = _state(env)
    cands = fixed_candidates(env.action_space.low, env.action_space.high)
    scores = [_play(env, state, c, victim, 7) for c in cands]
    assert np.array_equal(attack.last_adversary[0], cands[int(np.argmin(scores))])
    env.close()


def test_pr_mdp_plan_takes_over_on_the_universal_steps_and_leaves_the_rest_alone(victim):
    """Same seed, same takeover steps as the constant ā (one coin draw per step); a itself elsewhere."""
    from tests.test_threat_kinds import RecordingLinear  # noqa: F401  (the recorder pattern, here by hand)

    u = np.array([1.0, -1.0, 1.0])
    plan = PlanPRMDPAttack(alpha=0.1, tail=4, universal=u, seed=3)
    fixed = PRMDPAttack(alpha=0.1, adversary=FixedAdversary(u), seed=3)
    env = victim.make_env(ENV)
    took = {}
    for name, attack in (("plan", plan), ("fixed", fixed)):
        obs, _ = env.reset(seed=2)
        attack.reset(1, env.action_space)
        marks = []
        for _ in range(60):
            a = victim.act(obs[None], deterministic=True)
            delta = attack.perturb(victim, obs[None], a, rows=np.array([0]), sims=EnvListSims([env]))
            executed = apply(a, delta, env.action_space.low, env.action_space.high).astype(np.float32)
            if attack.took[0]:
                assert any(np.array_equal(executed[0], c.astype(np.float32)) for c in
                           fixed_candidates(env.action_space.low, env.action_space.high))
            else:
                assert np.array_equal(executed[0], np.clip(a[0], -1, 1).astype(np.float32)) and (delta == 0).all()
            marks.append(bool(attack.took[0]))
            obs, _, term, trunc, _ = env.step(executed[0])
            if term or trunc:
                break
        took[name] = marks
    n = min(len(took["plan"]), len(took["fixed"]))
    assert took["plan"][:n] == took["fixed"][:n] and sum(took["plan"][:n]) > 0
    env.close()


def test_nr_mdp_plan_executes_the_mix_with_a_candidate(victim):
    attack = PlanNRMDPAttack(alpha=0.3, tail=3, universal=np.zeros(3), seed=0)
    env = victim.make_env(ENV)
    obs, _ = env.reset(seed=4)
    attack.reset(1, env.action_space)
    cands = fixed_candidates(env.action_space.low, env.action_space.high)
    for _ in range(5):
        a = victim.act(obs[None], deterministic=True)
        delta = attack.perturb(victim, obs[None], a, rows=np.array([0]), sims=EnvListSims([env]))
        executed = apply(a, delta, env.action_space.low, env.action_space.high).astype(np.float32)
        abar = attack.last_adversary[0]
        assert any(np.array_equal(abar, c) for c in cands)
        want = mix(np.clip(a[0], -1, 1), abar, 0.3).astype(np.float32)
        assert np.array_equal(executed[0], want)
        obs, *_ = env.step(executed[0])
    env.close()


def test_the_takeover_plan_through_the_factory_and_evaluate(victim):
    threat = load_threat("pr-mdp")
    attack = build_kind_attack(threat, "plan", budget=0.05, env_id=ENV, victim=victim, seed=0, eval_seed=0, tail=10)
    assert attack.config()["adversary"]["universal"] is not None and attack.tail == 10
    res = evaluate(victim, ENV, attack, episodes=1, seed=0, max_steps=120)
    assert res.returns.shape == (1,) and np.isfinite(res.returns).all()


def test_coupled_plan_executes_within_both_bounds_from_both_sides(victim):
    threat = load_threat("coupled")
    eps = 0.01
    attack = build_kind_attack(threat, "plan", budget=eps, env_id=ENV, victim=victim, seed=0, eval_seed=0,
                               tail=3, candidates=2)
    b = threat.param("step_bound", ENV)
    env = victim.make_env(ENV)
    obs, _ = env.reset(seed=1)
    attack.reset(1, env.action_space)
    prev, deltas = np.zeros(3), []
    for t in range(40):
        a = victim.act(obs[None], deterministic=True)
        delta = attack.perturb(victim, obs[None], a, rows=np.array([0]), sims=EnvListSims([env]))[0]
        deltas.append(delta)
        assert np.linalg.norm(delta) <= b * (1 + 1e-9)
        if t:
            assert np.linalg.norm(delta - prev) <= eps * (1 + 1e-9)
        prev = delta
        obs, _, term, _, _ = env.step(apply(a, delta[None], env.action_space.low,
                                            env.action_space.high)[0].astype(np.float32))
        if term:
            break
    deltas = np.array(deltas)
    assert np.abs(deltas).max() > 0  # it does perturb
    # and every candidate the planner scores is coupled-feasible (the projection its rollouts use)
    inner = attack.inner
    X = np.random.default_rng(0).normal(size=(1, 5, int(inner.h[0]) + inner.tail, 3))
    P = inner.project(X, np.array([0]))
    first = feasible(P[0, :, 0], np.repeat(attack.prev[[0]], 5, axis=0), step_bound=b, coupling=eps,
                     has_prev=np.repeat(attack.has_prev[[0]], 5))
    later = feasible(P[0, :, 1:].reshape(-1, 3), P[0, :, :-1].reshape(-1, 3), step_bound=b, coupling=eps)
    assert first.all() and later.all()
    env.close()
