"""Widening a vanilla agent into a memory agent (prev_action): same actions, same statistics, one-line refusals,
and a fine-tune from it whose saved model loads and evaluates on the wrapped env."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import torch
import yaml

from robust_rl.errors import UserError

ENV = "Pendulum-v1"


def _spaces():
    """(observation, action) spaces of Pendulum with the previous action appended."""
    import gymnasium as gym

    from robust_rl.envs.prev_action import PrevActionEnv

    env = PrevActionEnv(gym.make(ENV))
    out = env.observation_space, env.action_space
    env.close()
    return out


def _vanilla(tmp_path, algo="ppo"):
    """A tiny model trained a few steps on Pendulum under VecNormalize, saved with its statistics."""
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    venv = VecNormalize(make_vec_env(ENV, n_envs=1, seed=0), norm_reward=False)
    if algo == "ppo":
        model = PPO("MlpPolicy", venv, n_steps=64, batch_size=32, n_epochs=1, seed=0, device="cpu",
                    policy_kwargs={"net_arch": [8]})
        model.learn(128)
    else:
        model = SAC("MlpPolicy", venv, learning_starts=16, batch_size=16, seed=0, device="cpu",
                    policy_kwargs={"net_arch": [8]})
        model.learn(48)
    folder = tmp_path / f"vanilla-{algo}"
    folder.mkdir()
    model.save(folder / "model.zip")
    venv.save(str(folder / "vecnormalize.pkl"))
    venv.close()
    return folder


def _load_stats(path):
    with open(path, "rb") as fh:
        return pickle.load(fh)


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_widened_model_acts_as_the_vanilla_one_through_vecnormalize(tmp_path, algo):
    from stable_baselines3 import PPO, SAC

    from robust_rl.agents.victims import ObsNormalizer
    from robust_rl.train.memory_init import expand_for_prev_action

    cls = PPO if algo == "ppo" else SAC
    folder = _vanilla(tmp_path, algo)
    obs_space, act_space = _spaces()
    path = expand_for_prev_action(folder / "model.zip", obs_space, act_space, tmp_path / "wide", algo_cls=cls)
    old, new = cls.load(folder / "model.zip", device="cpu"), cls.load(path, device="cpu")
    assert new.observation_space.shape == (4,) and old.observation_space.shape == (3,)
    norm_old = ObsNormalizer.from_vecnormalize(_load_stats(folder / "vecnormalize.pkl"))
    norm_new = ObsNormalizer.from_vecnormalize(_load_stats(tmp_path / "wide" / "vecnormalize.pkl"))
    rng = np.random.default_rng(1)
    raw = rng.uniform(-1, 1, (64, 3)) * np.array([1.0, 1.0, 8.0])
    prev = rng.uniform(-2, 2, (64, 1))  # the appended action: arbitrary, non-zero
    assert np.all(np.abs(prev) > 0)
    wide = np.concatenate([raw, prev], axis=1)
    a_old, _ = old.predict(norm_old(raw).astype(np.float32), deterministic=True)
    a_new, _ = new.predict(norm_new(wide).astype(np.float32), deterministic=True)
    np.testing.assert_allclose(a_new, a_old, rtol=1e-6, atol=1e-6)
    with torch.no_grad():
        o_old = torch.as_tensor(norm_old(raw), dtype=torch.float32)
        o_new = torch.as_tensor(norm_new(wide), dtype=torch.float32)
        if algo == "ppo":  # the value net reads the observation too
            v_old, v_new = old.policy.predict_values(o_old), new.policy.predict_values(o_new)
        else:  # the critics read concat(obs, action): the action columns moved right, unchanged
            act = torch.as_tensor(rng.uniform(-1, 1, (64, 1)), dtype=torch.float32)
            v_old = torch.cat(old.critic(o_old, act), 1)
            v_new = torch.cat(new.critic(o_new, act), 1)
            t_old = torch.cat(old.critic_target(o_old, act), 1)
            t_new = torch.cat(new.critic_target(o_new, act), 1)
            np.testing.assert_allclose(t_new.numpy(), t_old.numpy(), rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(v_new.numpy(), v_old.numpy(), rtol=1e-6, atol=1e-6)


def test_statistics_keep_the_original_columns_bit_for_bit(tmp_path):
    from stable_baselines3 import PPO

    from robust_rl.train.memory_init import expand_for_prev_action

    folder = _vanilla(tmp_path)
    obs_space, act_space = _spaces()
    expand_for_prev_action(folder / "model.zip", obs_space, act_space, tmp_path / "wide", algo_cls=PPO)
    old = _load_stats(folder / "vecnormalize.pkl")
    new = _load_stats(tmp_path / "wide" / "vecnormalize.pkl")
    assert np.array_equal(new.obs_rms.mean[:3], old.obs_rms.mean)
    assert np.array_equal(new.obs_rms.var[:3], old.obs_rms.var)
    assert new.obs_rms.count == old.obs_rms.count and new.clip_obs == old.clip_obs and new.epsilon == old.epsilon
    # Pendulum's torque box is [-2, 2]: the appended column's mean is its centre, its var the squared half-width
    assert new.obs_rms.mean[3:].tolist() == [0.0] and new.obs_rms.var[3:].tolist() == [4.0]
    assert new.observation_space == obs_space


def test_wrong_shape_init_model_is_one_line(tmp_path):
    import gymnasium as gym

    from robust_rl.train.memory_init import check_init_spaces

    folder = _vanilla(tmp_path)
    obs_space, act_space = _spaces()
    assert check_init_spaces(folder / "model.zip", obs_space, act_space, prev_action=True) is True
    wrong = gym.spaces.Box(-1.0, 1.0, (6,))
    with pytest.raises(UserError, match=r"observes shape \(3,\) but this run observes \(6,\)") as info:
        check_init_spaces(folder / "model.zip", wrong, act_space, prev_action=True)
    assert "\n" not in str(info.value)
    with pytest.raises(UserError, match=r"observes shape \(3,\) but this run observes \(4,\)"):
        check_init_spaces(folder / "model.zip", obs_space, act_space, prev_action=False)


def _recipe(tmp_path, prev_action=True):
    recipe = tmp_path / "ppo.yaml"
    recipe.write_text(yaml.safe_dump({ENV: {
        "policy": "MlpPolicy", "n_timesteps": 128, "n_envs": 1, "n_steps": 64, "batch_size": 32, "n_epochs": 1,
        "normalize": {"norm_obs": True, "norm_reward": False}, "eval_freq": 1_000_000, "eval_episodes": 1,
        "policy_kwargs": {"net_arch": [8]}, "prev_action": prev_action}}))
    return recipe


def test_wrong_shape_init_model_exits_2_through_the_cli(tmp_path, capsys):
    from stable_baselines3 import PPO

    from robust_rl.cli import main

    other = PPO("MlpPolicy", "MountainCarContinuous-v0", n_steps=64, device="cpu", policy_kwargs={"net_arch": [8]})
    other.save(tmp_path / "mountaincar.zip")  # observes (2,), acts (1,): neither Pendulum's (3,) nor (3 + 1,)
    code = main(["train", str(_recipe(tmp_path)), "--env", ENV, "--init-from", str(tmp_path / "mountaincar.zip"),
                 "--timesteps", "128", "--out", str(tmp_path / "runs"), "--no-progress", "--eval-episodes", "0"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1
    assert "(2,)" in err and "(4,)" in err and "init_from" in err and "prev_action" in err


def test_memory_fine_tune_from_vanilla_trains_saves_and_evaluates_wrapped(tmp_path):
    from stable_baselines3 import PPO

    from robust_rl.agents import load_agent
    from robust_rl.envs.prev_action import PrevActionPipeline
    from robust_rl.eval import evaluate
    from robust_rl.train.runner import train

    folder = _vanilla(tmp_path)
    run = train(_recipe(tmp_path), ENV, timesteps=128, out=tmp_path / "runs", init_from=folder / "model.zip",
                progress=False)
    model = PPO.load(run / "model.zip", device="cpu")
    assert model.observation_space.shape == (4,)
    assert (run / "init-memory" / "model.zip").is_file()
    stats, vanilla = _load_stats(run / "vecnormalize.pkl"), _load_stats(folder / "vecnormalize.pkl")
    assert stats.obs_rms.mean.shape == (4,) and stats.obs_rms.count > vanilla.obs_rms.count  # continued vanilla's
    victim = load_agent(run / "model.zip")
    assert isinstance(victim.obs_pipeline, PrevActionPipeline)
    result = evaluate(victim, ENV, None, episodes=1, seed=0)
    assert len(result.returns) == 1 and np.isfinite(result.returns[0])
    # a plain (vanilla) run folder is not wrapped
    assert load_agent(folder / "model.zip").obs_pipeline is None
