"""PrevActionEnv: snapshots with the wrapper are bit-exact, and the appended action is the executed one."""

from __future__ import annotations

import numpy as np
import pytest

from robust_rl.envs import make_env
from robust_rl.envs.prev_action import PrevActionEnv, PrevActionPipeline
from robust_rl.envs.snapshot import capture, fork, restore


def _run(env, actions):
    out = []
    for a in actions:
        obs, r, term, trunc, _ = env.step(a)
        out.append((obs.copy(), r, term, trunc))
    return out


@pytest.mark.parametrize("env_id", ["Hopper-v5", "LunarLanderContinuous-v3"])
def test_snapshot_restore_and_fork_are_bit_exact_with_the_wrapper(env_id):
    env = PrevActionEnv(make_env(env_id))
    d = env.action_space.shape[0]
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=3)
    assert obs.shape == (env.observation_space.shape[0],) and np.all(obs[-d:] == 0)
    for a in 1.5 * rng.uniform(-1, 1, (12, d)):  # some outside the box: the appended one is clipped
        obs, *_ = env.step(a)
    snap = capture(env)
    assert snap[0] == "prev_action" and np.array_equal(snap[2].astype(obs.dtype), obs[-d:])
    actions = 1.5 * rng.uniform(-1, 1, (15, d))
    first = _run(env, actions)
    twin = fork(env)  # forked now (after the 15 steps), then both replay nothing: same state
    restore(env, snap)
    again = _run(env, actions)
    for (o1, r1, t1, u1), (o2, r2, t2, u2) in zip(first, again):
        assert np.array_equal(o1, o2) and r1 == r2 and t1 == t2 and u1 == u2
    more = 1.5 * rng.uniform(-1, 1, (5, d))
    restore(env, snap)
    _run(env, actions)
    a_res, b_res = _run(env, more), _run(twin, more)
    for (o1, r1, *_), (o2, r2, *_) in zip(a_res, b_res):
        assert np.array_equal(o1, o2) and r1 == r2
    twin.close()
    env.close()


def test_appended_action_is_the_executed_one_under_an_attack():
    """Through the in-loop adversary wrapper: the obs tail equals MuJoCo's ctrl (what the simulator ran), which
    is clip(a + delta) and differs from the agent's own a."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from robust_rl.attacks.universal import UniversalAttack
    from robust_rl.train.adversarial import AdversarialActionVecEnv
    from robust_rl.train.callbacks import live_victim

    venv = DummyVecEnv([lambda: PrevActionEnv(make_env("Hopper-v5"))])
    model = PPO("MlpPolicy", venv, n_steps=64, seed=0, device="cpu", policy_kwargs={"net_arch": [8]})
    victim = live_victim(model, frozen=True)
    attack = UniversalAttack(budget=2.0, pattern=[[1.0, -1.0, 1.0]], horizon=5)
    adv = AdversarialActionVecEnv(venv, attack, seed=0)
    adv.victim = victim
    obs = adv.reset()
    base = venv.envs[0].unwrapped
    for _ in range(10):
        a = victim.act(obs, deterministic=True)
        obs, _r, done, _i = adv.step(a)
        if done[0]:
            break
        executed = np.clip(a + attack.pattern[0], -1, 1)[0].astype(np.float32)  # the env's action dtype
        np.testing.assert_array_equal(obs[0, -3:], base.data.ctrl)
        np.testing.assert_array_equal(obs[0, -3:], executed)
        assert not np.allclose(obs[0, -3:], np.clip(a[0], -1, 1))
    adv.close()


def test_pipeline_wraps_victim_envs():
    import gymnasium as gym

    env = PrevActionPipeline().wrap(gym.make("Pendulum-v1"), "Pendulum-v1")
    obs, _ = env.reset(seed=0)
    assert obs.shape == (4,) and obs[-1] == 0
    obs, *_ = env.step(np.array([5.0]))
    assert obs[-1] == 2.0  # clipped to Pendulum's box
    assert env.observation_space.contains(obs)
