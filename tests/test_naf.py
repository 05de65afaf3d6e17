"""NAF (continuous-action double DQN): the quadratic Q, the double-Q target, target updates, save/load, learning."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.noise import (
    NormalActionNoise,
    OrnsteinUhlenbeckActionNoise,
    VectorizedActionNoise,
)

from robust_rl.agents.registry import algo_class
from robust_rl.algos.naf import NAF, NAFPolicy

th.set_num_threads(1)
RECIPE = Path(__file__).resolve().parents[1] / "train" / "ddqn.yaml"


def _policy(obs_dim: int = 4, act_dim: int = 3, seed: int = 0, **kwargs) -> NAFPolicy:
    th.manual_seed(seed)
    obs_space = spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
    act_space = spaces.Box(-2.0, 2.0, (act_dim,), np.float32)
    return NAFPolicy(obs_space, act_space, lambda _: 1e-3, net_arch=[16], **kwargs)


class TargetEnv(gym.Env):
    """One-step toy task: observe s ~ U[-1, 1], act a in [-2, 2], reward -(a - s)^2; the optimum is a = s."""

    observation_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
    action_space = spaces.Box(-2.0, 2.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.state = self.np_random.uniform(-1, 1, size=(1,)).astype(np.float32)
        return self.state, {}

    def step(self, action):
        reward = -float((np.asarray(action).reshape(-1)[0] - self.state[0]) ** 2)
        return self.state, reward, True, False, {}


# --- the quadratic Q --------------------------------------------------------------------------------------


@pytest.mark.parametrize("diag_activation", ["exp", "softplus"])
def test_mu_is_the_argmax_and_a_stationary_point(diag_activation):
    policy = _policy(diag_activation=diag_activation)
    obs = th.randn(64, 4)
    _, mu, _ = policy.naf_terms(obs)
    assert mu.shape == (64, 3) and bool((mu.abs() <= 1).all())
    q_mu = policy.q_value(obs, mu)
    for scale in (1e-3, 0.1, 1.0):
        eps = scale * th.randn(64, 3)
        assert bool((q_mu >= policy.q_value(obs, mu + eps) - 1e-6).all())
    actions = mu.detach().clone().requires_grad_(True)
    (grad,) = th.autograd.grad(policy.q_value(obs, actions).sum(), actions)
    assert th.allclose(grad, th.zeros_like(grad), atol=1e-6)
    # ... and the gradient elsewhere is -P (a - mu), i.e. q_value is differentiable w.r.t. the actions
    _, _, p = policy.naf_terms(obs)
    actions = (mu + 0.3 * th.randn(64, 3)).detach().requires_grad_(True)
    (grad,) = th.autograd.grad(policy.q_value(obs, actions).sum(), actions)
    assert th.allclose(grad, -(p @ (actions - mu).unsqueeze(-1)).squeeze(-1), atol=1e-5)


def test_p_is_symmetric_positive_definite_and_q_matches_the_formula():
    policy = _policy(obs_dim=5, act_dim=4, seed=1)
    for scale in (0.1, 1.0, 5.0):
        obs = scale * th.randn(128, 5)
        value, mu, p = policy.naf_terms(obs)
        assert value.shape == (128,) and mu.shape == (128, 4) and p.shape == (128, 4, 4)
        assert th.allclose(p, p.transpose(-1, -2))
        th.linalg.cholesky(p.double())  # raises if not positive definite
        assert bool((th.linalg.eigvalsh(p.double()) > 0).all())
        actions = 2 * th.rand(128, 4) - 1
        diff = (actions - mu).unsqueeze(-1)
        expected = value - 0.5 * (diff.transpose(-1, -2) @ p @ diff).reshape(-1)
        assert th.allclose(policy.q_value(obs, actions), expected, rtol=1e-4, atol=1e-4)


def test_predict_returns_the_unscaled_greedy_action():
    policy = _policy()
    obs = np.random.default_rng(0).normal(size=(8, 4)).astype(np.float32)
    action, _ = policy.predict(obs, deterministic=True)
    mu = policy.naf_terms(th.as_tensor(obs))[1].detach().numpy()
    np.testing.assert_allclose(action, 2.0 * mu, rtol=1e-5, atol=1e-6)  # the box is [-2, 2]


# --- the algorithm ----------------------------------------------------------------------------------------


def _model(env: str = "Pendulum-v1", **kwargs) -> NAF:
    kwargs = {"learning_starts": 100, "batch_size": 32, "seed": 0, "device": "cpu",
              "policy_kwargs": {"net_arch": [16]}, **kwargs}
    return NAF("MlpPolicy", env, **kwargs)


def _perturb_target(model: NAF, scale: float = 0.3) -> None:
    with th.no_grad():
        for param in model.policy.naf_net_target.parameters():
            param.add_(scale * th.randn_like(param))


def test_td_target_uses_the_online_mu_and_the_target_network():
    model = _model(gamma=0.9)
    _perturb_target(model)
    policy = model.policy
    next_obs = th.randn(16, 3)
    rewards = th.randn(16, 1)
    dones = th.zeros(16, 1)
    dones[::3] = 1.0
    with th.no_grad():
        mu_online = policy.naf_terms(next_obs)[1]
        v_t, mu_t, p_t = policy.naf_terms(next_obs, target=True)
        diff = (mu_online - mu_t).unsqueeze(-1)
        q_t = v_t - 0.5 * (diff.transpose(-1, -2) @ p_t @ diff).reshape(-1)
        expected = rewards.reshape(-1) + 0.9 * (1 - dones.reshape(-1)) * q_t
        target = model._td_target(next_obs, rewards, dones)
    assert target.shape == (16,)
    assert th.allclose(target, expected, atol=1e-5)
    # not the single-network alternatives: V_target(s') (= Q_target at mu_target) or the online Q
    v_only = rewards.reshape(-1) + 0.9 * (1 - dones.reshape(-1)) * v_t
    online = rewards.reshape(-1) + 0.9 * (1 - dones.reshape(-1)) * policy.naf_terms(next_obs)[0]
    alive = dones.reshape(-1) == 0
    assert not th.allclose(target[alive], v_only[alive], atol=1e-3)
    assert not th.allclose(target[alive], online[alive], atol=1e-3)
    assert th.allclose(target[~alive], rewards.reshape(-1)[~alive])
    # reward scale and per-sample (n-step) discounts
    model.reward_scale = 0.1
    scaled = model._td_target(next_obs, rewards, dones, discounts=th.full((16, 1), 0.5))
    assert th.allclose(scaled, 0.1 * rewards.reshape(-1) + 0.5 * (1 - dones.reshape(-1)) * q_t, atol=1e-5)


def _params(module: th.nn.Module) -> list[th.Tensor]:
    return [p.detach().clone() for p in module.parameters()]


def test_soft_update_moves_the_target_by_tau():
    model = _model(tau=0.1)
    model.learn(150)  # fills the buffer; a few updates happen after learning_starts
    _perturb_target(model)
    before = _params(model.policy.naf_net_target)
    model.train(gradient_steps=1, batch_size=32)
    online = _params(model.policy.naf_net)
    for old, new, theta in zip(before, model.policy.naf_net_target.parameters(), online, strict=True):
        assert th.allclose(new, 0.9 * old + 0.1 * theta, atol=1e-6)


def test_hard_update_every_target_update_interval_steps():
    model = _model(tau=1.0, target_update_interval=3)
    model.learn(150)
    model._n_updates = 0
    _perturb_target(model)
    before = _params(model.policy.naf_net_target)
    model.train(gradient_steps=2, batch_size=32)
    assert all(th.equal(a, b) for a, b in zip(before, model.policy.naf_net_target.parameters(), strict=True))
    model.train(gradient_steps=1, batch_size=32)
    assert all(th.equal(a, b) for a, b in zip(model.policy.naf_net.parameters(),
                                               model.policy.naf_net_target.parameters(), strict=True))


def test_train_logs_and_changes_the_online_network():
    model = _model()
    model.learn(300)
    assert model._n_updates == 200
    assert {"train/loss", "train/q_mean", "train/n_updates"} <= set(model.logger.name_to_value)
    before = _params(model.policy.naf_net)
    model.train(gradient_steps=1, batch_size=32)
    assert model.logger.name_to_value["train/n_updates"] == 201
    assert np.isfinite(model.logger.name_to_value["train/loss"])
    assert np.isfinite(model.logger.name_to_value["train/q_mean"])
    assert not all(th.equal(a, b) for a, b in zip(before, model.policy.naf_net.parameters(), strict=True))


def test_save_load_round_trip(tmp_path):
    model = _model(exploration_noise="ou", exploration_final_std=0.02)
    model.learn(300)
    model.save(tmp_path / "naf.zip")
    loaded = NAF.load(tmp_path / "naf.zip", device="cpu")
    assert isinstance(loaded.policy, NAFPolicy)
    obs = np.random.default_rng(1).uniform(-1, 1, size=(32, 3)).astype(np.float32)
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0],
                                  loaded.predict(obs, deterministic=True)[0])
    obs_t, act_t = th.as_tensor(obs), th.rand(32, 1) * 2 - 1
    for target in (False, True):
        assert th.equal(model.policy.q_value(obs_t, act_t, target=target),
                        loaded.policy.q_value(obs_t, act_t, target=target))
    assert isinstance(loaded.action_noise, OrnsteinUhlenbeckActionNoise)
    assert loaded.exploration_final_std == 0.02 and loaded.policy.net_arch == [16]
    # training continues after loading, with an env
    loaded.set_env(make_vec_env("Pendulum-v1", n_envs=1, seed=3))
    loaded.learn(50, reset_num_timesteps=False)


def test_exploration_noise_options():
    assert isinstance(_model().action_noise, NormalActionNoise)
    assert isinstance(_model(exploration_noise="ou").action_noise, OrnsteinUhlenbeckActionNoise)
    assert _model(exploration_std=0.0).action_noise is None
    mine = NormalActionNoise(np.zeros(1), np.full(1, 0.5))
    model = _model(action_noise=mine, exploration_final_std=0.0)
    model.learn(120)
    assert model.action_noise is mine and mine._sigma[0] == 0.5  # the user's noise is never decayed
    env = make_vec_env("Pendulum-v1", n_envs=2, seed=0)
    model = _model(env=env, exploration_std=0.3, exploration_final_std=0.05, exploration_fraction=0.5)
    model.learn(200)
    assert isinstance(model.action_noise, VectorizedActionNoise)
    assert model.current_exploration_std == pytest.approx(0.05)
    assert all(n._sigma[0] == pytest.approx(0.05) for n in model.action_noise.noises)


@pytest.mark.parametrize("kwargs, match", [
    ({"loss": "l1"}, "loss must be one of"),
    ({"tau": 0.0}, "tau must be in"),
    ({"target_update_interval": 0}, "target_update_interval must be a positive integer"),
    ({"exploration_noise": "uniform"}, "exploration_noise must be one of"),
    ({"exploration_std": -0.1}, "exploration_std must be >= 0"),
    ({"max_grad_norm": 0.0}, "max_grad_norm must be > 0"),
    ({"reward_scale": 0.0}, "reward_scale must be > 0"),
    ({"policy_kwargs": {"net_arch": {"pi": [16]}}}, "net_arch must be a list"),
    ({"policy_kwargs": {"diag_activation": "relu"}}, "diag_activation must be one of"),
])
def test_bad_arguments_raise_value_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        _model(**kwargs)


def test_recipe_file_entries_are_valid_naf_arguments():
    from robust_rl.train.recipes import resolve_recipe, split_recipe

    assert algo_class("ddqn") is NAF and algo_class("naf") is NAF
    for env_id in ("Pendulum-v1", "LunarLanderContinuous-v3", "BipedalWalker-v3"):
        recipe = resolve_recipe(RECIPE, env_id)
        assert recipe.pop("algo") == "ddqn"
        runner, kwargs = split_recipe(recipe, NAF)
        assert runner["n_timesteps"] > 0
        if env_id == "Pendulum-v1":
            NAF(env=env_id, **{**kwargs, "buffer_size": 1000})


def test_runner_trains_and_saves_a_naf_model(tmp_path):
    from robust_rl.train.runner import train

    run = train(RECIPE, "Pendulum-v1", seed=0, timesteps=1100, out=tmp_path, progress=False)
    assert (run / "done.json").is_file()
    model = NAF.load(run / "model.zip", device="cpu")
    assert model.num_timesteps == 1100 and model._n_updates == 100
    assert model.policy.optimizer.defaults["foreach"] is True  # policy_kwargs.optimizer_kwargs from the recipe


# --- learning ---------------------------------------------------------------------------------------------


def test_learns_the_optimal_action_of_a_toy_task():
    env = make_vec_env(TargetEnv, n_envs=1, seed=0)
    model = NAF("MlpPolicy", env, learning_starts=200, batch_size=64, learning_rate=3e-3, exploration_std=0.3,
                policy_kwargs={"net_arch": [32]}, seed=0, device="cpu")
    states = np.linspace(-1, 1, 41, dtype=np.float32).reshape(-1, 1)
    random_error = np.abs(model.predict(states, deterministic=True)[0] - states).mean()
    model.learn(1500)
    error = np.abs(model.predict(states, deterministic=True)[0] - states).mean()
    assert error < 0.1 < random_error, (error, random_error)  # a random policy is ~0.6 off on average


@pytest.mark.expensive
def test_learns_pendulum():
    model = NAF("MlpPolicy", "Pendulum-v1", learning_starts=1000, exploration_std=0.3, loss="mse",
                policy_kwargs={"net_arch": [256, 256]}, seed=0, device="cpu")
    model.learn(6000)
    mean_return, _ = evaluate_policy(model, make_vec_env("Pendulum-v1", n_envs=1, seed=123), n_eval_episodes=10)
    assert mean_return > -400, mean_return  # a random policy gets about -1200; seeds 0-2 give about -140
