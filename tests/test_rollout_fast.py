"""The batched MuJoCo step (``robust_rl.envs.mujoco_batch``) against gymnasium's own ``step``: the same
observations, rewards and terminations bit for bit, step by step and over whole closed-loop rollouts, on
random perturbation sequences that make some copies fall."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

import robust_rl.envs.rollout as rollout
from robust_rl.envs import capture, make_env, restore
from robust_rl.envs.mujoco_batch import batch_stepper, views_for
from robust_rl.envs.rollout import closed_loop

ENVS = [("Hopper-v5", {}), ("Walker2d-v5", {}), ("HalfCheetah-v5", {}),
        ("Hopper-v5", {"exclude_current_positions_from_observation": False, "ctrl_cost_weight": 0.01,
                       "healthy_reward": 0.5, "healthy_z_range": (0.9, 2.0)}),
        ("Walker2d-v5", {"terminate_when_unhealthy": False, "forward_reward_weight": 2.0})]


def _policy(obs_dim, d, seed=0):
    """A fixed nonlinear policy (closed loop: every observation feeds the next action)."""
    w = np.random.default_rng(seed).standard_normal((obs_dim, d)) * 0.3

    def policy(obs):
        return np.tanh(np.asarray(obs) @ w)

    return policy


def _walked(env_id, kwargs, seed, steps=15):
    env = make_env(env_id, **kwargs)
    obs, _ = env.reset(seed=seed)
    policy = _policy(obs.shape[0], env.action_space.shape[0], seed)
    for _ in range(steps):
        obs, *_ = env.step(policy(obs[None])[0].astype(np.float32))
    return env, obs


@pytest.mark.parametrize("env_id, kwargs", ENVS)
def test_batched_step_equals_the_env_step_bit_for_bit(env_id, kwargs):
    env, _obs = _walked(env_id, kwargs, seed=1)
    base = env.unwrapped
    n, d = 5, env.action_space.shape[0]
    datas = [mujoco.MjData(base.model) for _ in range(n)]
    for data in datas:
        mujoco.mj_copyData(data, base.model, base.data)
    step = batch_stepper(env, views_for(datas))
    assert step is not None
    copies = []
    for _ in range(n):
        copy = make_env(env_id, **kwargs)
        restore(copy, capture(env))
        copies.append(copy)
    rng = np.random.default_rng(2)
    live = np.arange(n)
    terminated_seen = False
    for _k in range(60):
        actions = rng.uniform(-1, 1, (live.size, d)).astype(np.float32)
        obs, rewards, term = step(live, actions)
        for c, i in enumerate(live):
            o, r, t, _tr, _info = copies[i].unwrapped.step(actions[c])
            assert np.array_equal(obs[c], o) and obs.dtype == o.dtype
            assert rewards[c] == r and type(rewards[c]) is np.float64
            assert bool(term[c]) == bool(t)
        live = live[~term]
        terminated_seen |= bool(term.any())
        if live.size == 0:
            break
    if env_id == "Hopper-v5" and kwargs.get("terminate_when_unhealthy", True):
        assert terminated_seen  # the random actions make it fall: the termination path is exercised
    for copy in copies:
        copy.close()
    env.close()


@pytest.mark.parametrize("env_id", ["Hopper-v5", "Walker2d-v5"])
def test_fast_closed_loop_equals_the_reference_path(env_id, monkeypatch):
    """Two rows, four candidates, mixed rollout lengths, δ's large enough that some copies terminate early."""
    envs, obs = zip(*(_walked(env_id, {}, seed=s) for s in (3, 4)))
    policy = _policy(obs[0].shape[0], envs[0].action_space.shape[0])
    rng = np.random.default_rng(5)
    for scale in (0.1, 0.8):
        deltas = rng.uniform(-scale, scale, (2, 4, 40, envs[0].action_space.shape[0]))
        lengths = np.array([40, 23])
        outs = {}
        for fast in (True, False):
            monkeypatch.setattr(rollout, "FAST_MUJOCO", fast)
            outs[fast] = closed_loop(list(envs), [0, 1], deltas, lengths, policy, gamma=0.97, obs=np.stack(obs))
        a, b = outs[True], outs[False]
        for field in ("returns", "alive", "final_obs", "steps"):
            assert np.array_equal(getattr(a, field), getattr(b, field)), field
        assert a.steps[1].max() <= 23
        if scale == 0.8 and env_id == "Hopper-v5":
            assert not a.alive.all()
    for env in envs:
        env.close()


def test_other_mujoco_envs_fall_back_to_their_own_step():
    env = make_env("InvertedPendulum-v5")
    env.reset(seed=0)
    assert batch_stepper(env, views_for([mujoco.MjData(env.unwrapped.model)])) is None
    env.close()


@pytest.mark.parametrize("path", ["pooled", "forks"])
def test_a_memory_layer_above_mujoco_is_rolled_out_as_its_own_copies_step(path, monkeypatch) -> None:
    """A memory agent's env (PrevActionEnv over the MuJoCo env's exact layer) is the exact layer closed_loop
    sees: every observation the policy reads in a rollout carries the previous action, and the returns and
    final observations equal stepping forks of the layer by hand, bit for bit, on the pooled path (which rebuilds
    the layer's observations) and on the forks' (taken when the pooled path is not offered)."""
    from robust_rl.envs import fork
    from robust_rl.envs.prev_action import PrevActionEnv

    if path == "pooled":  # the forks must not be what answers
        monkeypatch.setattr(rollout, "_forks", lambda *a, **k: pytest.fail("rolled out through forks"))
    else:
        monkeypatch.setattr(PrevActionEnv, "appends_action", False)
    env = PrevActionEnv(make_env("Hopper-v5"))
    obs, _ = env.reset(seed=4)
    policy = _policy(obs.shape[0], 3, 2)
    for _ in range(10):
        obs, *_ = env.step(policy(obs[None])[0].astype(np.float32))
    rng = np.random.default_rng(1)
    deltas = rng.normal(0.0, 0.4, (1, 3, 12, 3))
    out = closed_loop([env], [0], deltas, [12], policy, gamma=0.97, obs=obs[None])
    for j in range(3):
        copy = fork(env)
        o, ret, disc = obs, 0.0, 1.0
        for k in range(12):
            a = np.clip(policy(o[None])[0] + deltas[0, j, k], -1, 1).astype(np.float32)
            o, r, term, trunc, _ = copy.step(a)
            ret += disc * r
            disc *= 0.97
            if term:
                break
        assert out.returns[0, j] == ret
        np.testing.assert_array_equal(out.final_obs[0, j], o)
        np.testing.assert_array_equal(out.final_obs[0, j][-3:], np.clip(a, -1, 1))


def test_steps_left_counts_through_a_memory_layer() -> None:
    """The time limit caps rollouts of a memory agent's env as of the bare env: 10 steps in, 990 are left."""
    from robust_rl.envs.prev_action import PrevActionEnv
    from robust_rl.envs.rollout import steps_left

    env = PrevActionEnv(make_env("Hopper-v5"))
    env.reset(seed=0)
    for _ in range(10):
        env.step(np.zeros(3, np.float32))
    assert steps_left(env) == 990
