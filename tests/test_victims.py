"""Victims: loading SB3 zips, closed-form gradients = autograd, normalisation, clear errors."""

import pickle

import gymnasium as gym
import numpy as np
import pytest
import torch

from robust_rl.agents import guess_algo, load_agent


@pytest.mark.parametrize("algo", ["ppo", "a2c", "sac", "td3", "ddpg"])
def test_load_guess_and_act_within_bounds(tiny_models, algo):
    path = tiny_models(algo, "Pendulum-v1")
    expected_algo = "td3" if algo == "ddpg" else algo  # DDPG saves TD3's policy class; TD3 loads it exactly
    assert guess_algo(path) == expected_algo
    victim = load_agent(path)
    assert victim.algo == expected_algo
    obs = np.random.default_rng(0).normal(size=(7, 3))
    actions = victim.act(obs)
    assert actions.shape == (7, 1)
    assert (actions >= -2).all() and (actions <= 2).all()
    # Same as SB3's own predict (deterministic).
    expected, _ = victim.model.predict(obs.astype(np.float32), deterministic=True)
    assert np.allclose(actions, expected, atol=1e-6)


@pytest.mark.parametrize("kind", ["density", "log_density"])
def test_gaussian_closed_form_gradient_equals_autograd(tiny_models, kind):
    victim = load_agent(tiny_models("ppo", "LunarLanderContinuous-v3"), surrogate=kind)
    rng = np.random.default_rng(1)
    obs = rng.normal(size=(9, 8))
    a = torch.as_tensor(victim.act(obs) + rng.normal(scale=0.3, size=(9, 2)), dtype=torch.float64)
    x = a.clone().requires_grad_(True)
    (auto,) = torch.autograd.grad(victim.surrogate(obs, x).sum(), x)
    closed = victim.grad_fn(obs)(a.numpy())
    assert np.allclose(closed, auto.numpy(), rtol=1e-9, atol=1e-12)


def test_gaussian_surrogate_is_the_policy_density(tiny_models):
    victim = load_agent(tiny_models("ppo", "Pendulum-v1"), surrogate="log_density")
    obs = np.random.default_rng(2).normal(size=(5, 3))
    a = torch.as_tensor(np.random.default_rng(3).normal(size=(5, 1)))
    dist = victim.policy.get_distribution(victim.obs_tensor(obs))
    expected = dist.log_prob(a.float()).double()
    assert torch.allclose(victim.surrogate(obs, a), expected, atol=1e-5)
    dens = load_agent(tiny_models("ppo", "Pendulum-v1"), surrogate="density")
    assert torch.allclose(dens.surrogate(obs, a), expected.exp(), rtol=1e-5)


def test_q_victim_surrogate_is_min_of_twin_critics(tiny_models):
    victim = load_agent(tiny_models("sac", "Pendulum-v1"))
    obs = np.random.default_rng(4).normal(size=(6, 3))
    a = torch.as_tensor(np.random.default_rng(5).uniform(-2, 2, size=(6, 1)))
    q1, q2 = victim.policy.critic(victim.obs_tensor(obs), (a / 2.0).float())  # Pendulum box is [-2, 2]
    assert torch.allclose(victim.surrogate(obs, a), torch.minimum(q1, q2).squeeze(-1).double(), atol=1e-6)
    assert victim.grad_fn(obs) is None  # critics use autograd


def test_vecnormalize_statistics_beside_the_model_are_applied(tiny_models, tmp_path):
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    src = tiny_models("ppo", "Pendulum-v1")
    model_path = tmp_path / "model.zip"
    model_path.write_bytes(src.read_bytes())
    vn = VecNormalize(DummyVecEnv([lambda: gym.make("Pendulum-v1")]))
    vn.obs_rms.mean = np.array([1.0, -1.0, 0.5])
    vn.obs_rms.var = np.array([4.0, 0.25, 1.0])
    vn.save(str(tmp_path / "vecnormalize.pkl"))
    victim = load_agent(model_path)
    obs = np.array([[3.0, 0.0, 0.5]])
    expected = (obs - vn.obs_rms.mean) / np.sqrt(vn.obs_rms.var + vn.epsilon)
    assert np.allclose(victim.obs_tensor(obs).numpy(), expected, atol=1e-6)
    plain = load_agent(src)
    assert plain.normalizer is None


def test_bad_model_files_give_clear_errors(tmp_path, tiny_models):
    with pytest.raises(ValueError, match="not found"):
        load_agent(tmp_path / "missing.zip")
    corrupt = tmp_path / "corrupt.zip"
    corrupt.write_bytes(b"this is not a zip")
    with pytest.raises(ValueError, match="not a valid SB3 model"):
        load_agent(corrupt)
    bad_stats = tmp_path / "m" / "model.zip"
    bad_stats.parent.mkdir()
    bad_stats.write_bytes(tiny_models("ppo", "Pendulum-v1").read_bytes())
    (bad_stats.parent / "vecnormalize.pkl").write_bytes(pickle.dumps({"not": "stats"}))
    with pytest.raises(ValueError, match="VecNormalize"):
        load_agent(bad_stats)
    with pytest.raises(ValueError, match="unknown algorithm"):
        load_agent(tiny_models("ppo", "Pendulum-v1"), algo="dqnx")
    with pytest.raises(ValueError, match="surrogate 'q' is not available"):
        load_agent(tiny_models("ppo", "Pendulum-v1"), surrogate="q")


def test_discrete_action_space_is_refused(tiny_models):
    with pytest.raises(ValueError, match="continuous Box action space"):
        load_agent(tiny_models("ppo", "CartPole-v1"))


def test_env_mismatch_is_refused(tiny_models):
    victim = load_agent(tiny_models("ppo", "Pendulum-v1"))
    env = gym.make("LunarLanderContinuous-v3")
    with pytest.raises(ValueError, match="expects observations of shape"):
        victim.check_env(env)
    env.close()


@pytest.mark.parametrize("activation", ["Tanh", "ReLU", "ELU", "LeakyReLU", "SiLU"])
def test_numpy_actor_matches_the_torch_policy(tmp_path, activation):
    import torch.nn as nn
    from stable_baselines3 import PPO

    from robust_rl.agents.victims import GaussianPolicyVictim

    env = gym.make("LunarLanderContinuous-v3")
    model = PPO("MlpPolicy", env, seed=0, device="cpu",
                policy_kwargs={"net_arch": {"pi": [16, 16], "vf": [8]}, "activation_fn": getattr(nn, activation)})
    fast = GaussianPolicyVictim(model, algo="ppo")
    slow = GaussianPolicyVictim(model, algo="ppo", fast=False)
    assert fast._fast is not None and slow._fast is None
    obs = np.random.default_rng(0).normal(size=(32, 8)) * 3
    mean_f, std_f = fast.params(obs)
    mean_s, std_s = slow.params(obs)
    assert np.allclose(mean_f, mean_s, atol=1e-5) and np.allclose(std_f, std_s)
    assert np.allclose(fast.act(obs), slow.act(obs), atol=1e-5)
    expected, _ = model.predict(obs.astype(np.float32), deterministic=True)
    assert np.allclose(fast.act(obs), expected, atol=1e-5)
    env.close()


def test_unsupported_layers_fall_back_to_torch():
    import torch.nn as nn
    from stable_baselines3 import PPO

    from robust_rl.agents.victims import GaussianPolicyVictim

    env = gym.make("Pendulum-v1")
    model = PPO("MlpPolicy", env, seed=0, device="cpu", policy_kwargs={"net_arch": [8], "activation_fn": nn.Softsign})
    victim = GaussianPolicyVictim(model, algo="ppo")
    assert victim._fast is None
    assert victim.act(np.zeros((2, 3))).shape == (2, 1)
    env.close()
