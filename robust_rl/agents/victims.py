"""Victims: adapters over SB3 models that the attacks query.

A victim takes **raw env observations** (it applies saved VecNormalize statistics itself) and works in the
**env's action units** (SB3's [-1, 1] scaling for squashed policies is handled inside). Everything is
batched over rows (parallel episodes × look-ahead steps).

- ``act(obs, deterministic=True)`` -> actions ``(n, d)`` as the env would receive them (clipped to the box).
- ``surrogate_fn(obs)`` -> ``f(actions) -> (n,)``: a differentiable score, higher = better for the agent,
  that the attacks minimise. The action-independent work (network forward passes for a Gaussian policy's
  μ, σ or NAF's V, μ, P) is done once here, so K gradient steps on ``f`` are cheap tensor arithmetic;
  only critics that take the action as input (SAC, TD3, DDPG) run the network inside ``f``.
- ``surrogate(obs, actions)`` = ``surrogate_fn(obs)(actions)``.

Surrogates: PPO/A2C ``"density"`` (paper mode: the Gaussian density of the perturbed action) or
``"log_density"``; Q-based victims ``"q"`` (Q(s, a); for twin critics the minimum).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import gymnasium as gym
import numpy as np
import torch

SurrogateFn = Callable[[torch.Tensor], torch.Tensor]
GradFn = Callable[[np.ndarray], np.ndarray]


class ObsNormalizer:
    """Frozen VecNormalize observation statistics: clip((obs − mean) / sqrt(var + eps), ±clip_obs)."""

    def __init__(self, mean: np.ndarray, var: np.ndarray, epsilon: float, clip_obs: float):
        self.mean = np.asarray(mean, dtype=np.float64)
        self.std = np.sqrt(np.asarray(var, dtype=np.float64) + epsilon)
        self.clip_obs = float(clip_obs)

    @classmethod
    def from_vecnormalize(cls, vn) -> ObsNormalizer | None:
        if not getattr(vn, "norm_obs", True):
            return None
        return cls(vn.obs_rms.mean, vn.obs_rms.var, vn.epsilon, vn.clip_obs)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return np.clip((obs - self.mean) / self.std, -self.clip_obs, self.clip_obs).astype(np.float32)


class Victim:
    """Base adapter. Subclasses set ``surrogates`` and implement ``_surrogate_fn``."""

    surrogates: tuple[str, ...] = ()

    def __init__(self, model, *, algo: str, normalizer: ObsNormalizer | None = None,
                 surrogate: str | None = None, name: str | None = None):
        space = model.action_space
        if not isinstance(space, gym.spaces.Box):
            raise ValueError(f"action-space attacks need a continuous Box action space; this {algo} model has "
                             f"{space}. Use an agent for a continuous-control env")
        self.model = model
        self.policy = model.policy
        self.policy.set_training_mode(False)
        self.algo = algo
        self.name = name or algo
        self.normalizer = normalizer
        self.action_space = space
        self.observation_space = model.observation_space
        self.low = torch.as_tensor(space.low, dtype=torch.float64)
        self.high = torch.as_tensor(space.high, dtype=torch.float64)
        self.action_dim = int(np.prod(space.shape))
        surrogate = surrogate or self.surrogates[0]
        if surrogate not in self.surrogates:
            raise ValueError(f"surrogate {surrogate!r} is not available for a {algo} victim; use one of "
                             f"{', '.join(self.surrogates)}")
        self.surrogate_kind = surrogate

    # -- observations and actions ---------------------------------------------------------------------
    def obs_tensor(self, obs: np.ndarray) -> torch.Tensor:
        obs = np.asarray(obs)
        if obs.shape[1:] != self.observation_space.shape:
            raise ValueError(f"observation shape {obs.shape[1:]} does not match the model's "
                             f"{self.observation_space.shape}; use the env the model was trained on")
        if self.normalizer is not None:
            obs = self.normalizer(obs)
        return torch.as_tensor(obs, dtype=torch.float32)

    def scale(self, actions: torch.Tensor) -> torch.Tensor:
        """Env units -> SB3's [-1, 1] squashed units."""
        return 2.0 * (actions - self.low) / (self.high - self.low) - 1.0

    @torch.no_grad()
    def act(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        actions = self.policy._predict(self.obs_tensor(obs), deterministic=deterministic).cpu().numpy()
        actions = actions.reshape((-1, *self.action_space.shape)).astype(np.float64)
        if self.policy.squash_output:
            return self.low.numpy() + 0.5 * (actions + 1.0) * (self.high - self.low).numpy()
        return np.clip(actions, self.action_space.low, self.action_space.high)

    def check_env(self, env: gym.Env, env_id: str | None = None) -> None:
        """Raise ValueError if ``env``'s spaces do not match the model's."""
        name = env_id or getattr(getattr(env, "spec", None), "id", "the env")
        if not isinstance(env.action_space, gym.spaces.Box):
            raise ValueError(f"{name} has a {type(env.action_space).__name__} action space; action-space "
                             "attacks need a continuous Box action space")
        if env.observation_space.shape != self.observation_space.shape:
            raise ValueError(f"model {self.name!r} expects observations of shape {self.observation_space.shape} "
                             f"but {name} gives {env.observation_space.shape}; use the env it was trained on")
        if env.action_space.shape != self.action_space.shape or not (
                np.allclose(env.action_space.low, self.action_space.low)
                and np.allclose(env.action_space.high, self.action_space.high)):
            raise ValueError(f"model {self.name!r} acts in {self.action_space} but {name} expects "
                             f"{env.action_space}; use the env it was trained on")

    # -- surrogate --------------------------------------------------------------------------------------
    def surrogate_fn(self, obs: np.ndarray) -> SurrogateFn:
        """``f(actions (n, d) in env units, float64) -> (n,)``, differentiable; higher = better for the agent."""
        return self._surrogate_fn(self.obs_tensor(obs))

    def surrogate(self, obs: np.ndarray, actions: torch.Tensor) -> torch.Tensor:
        return self.surrogate_fn(obs)(actions)

    def grad_fn(self, obs: np.ndarray) -> GradFn | None:
        """Closed-form ``∇_a surrogate`` as a numpy function (m, d) -> (m, d), where one exists (Gaussian
        policies without squashing, NAF); ``None`` means use autograd through ``surrogate_fn``. Tests check
        that both agree."""
        return None

    def _surrogate_fn(self, obs: torch.Tensor) -> SurrogateFn:  # pragma: no cover - abstract
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name}, surrogate={self.surrogate_kind})"


class GaussianPolicyVictim(Victim):
    """PPO / A2C with a diagonal Gaussian (also gSDE, whose per-state distribution is diagonal too)."""

    surrogates = ("density", "log_density")

    def _surrogate_fn(self, obs: torch.Tensor) -> SurrogateFn:
        with torch.no_grad():
            dist = self.policy.get_distribution(obs).distribution
            mean = dist.mean.to(torch.float64).reshape(obs.shape[0], -1)
            std = dist.stddev.to(torch.float64).reshape(obs.shape[0], -1)
        squash = bool(self.policy.squash_output)
        const = -std.log().sum(-1) - 0.5 * mean.shape[-1] * math.log(2 * math.pi)
        density = self.surrogate_kind == "density"

        def f(actions: torch.Tensor) -> torch.Tensor:
            a = actions.to(torch.float64)
            correction = 0.0
            if squash:  # log-density of tanh(u): change of variables
                a = self.scale(a).clamp(-1 + 1e-6, 1 - 1e-6)
                correction = torch.log1p(-a.pow(2) + 1e-6).sum(-1)
                a = torch.atanh(a)
            logp = const - 0.5 * ((a - mean) / std).pow(2).sum(-1) - correction
            return logp.exp() if density else logp

        return f

    def grad_fn(self, obs: np.ndarray) -> GradFn | None:
        if self.policy.squash_output:
            return None
        mean, std = (t.numpy() for t in self.gaussian_params(obs))
        inv_var = 1.0 / std**2
        const = -np.log(std).sum(-1) - 0.5 * mean.shape[-1] * np.log(2 * np.pi)
        density = self.surrogate_kind == "density"

        def grad(a: np.ndarray) -> np.ndarray:
            diff = a - mean
            g = -diff * inv_var  # ∇ log p
            if density:  # ∇ p = p ∇ log p
                g *= np.exp(const - 0.5 * (diff * diff * inv_var).sum(-1))[:, None]
            return g

        return grad

    def gaussian_params(self, obs: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        with torch.no_grad():
            dist = self.policy.get_distribution(self.obs_tensor(obs)).distribution
        return dist.mean.to(torch.float64), dist.stddev.to(torch.float64)


class NAFVictim(Victim):
    """robust_rl's NAF double-Q agent: Q(s, a) = V(s) − ½ (a − μ)ᵀ P (a − μ) in scaled units."""

    surrogates = ("q",)

    def _surrogate_fn(self, obs: torch.Tensor) -> SurrogateFn:
        with torch.no_grad():
            value, mu, P = self.policy.naf_terms(obs)
        value, mu, P = value.to(torch.float64), mu.to(torch.float64), P.to(torch.float64)

        def f(actions: torch.Tensor) -> torch.Tensor:
            diff = self.scale(actions.to(torch.float64)) - mu
            return value - 0.5 * torch.einsum("ni,nij,nj->n", diff, P, diff)

        return f

    def grad_fn(self, obs: np.ndarray) -> GradFn | None:
        _value, mu_env, P_env = (t.numpy() for t in self.quadratic_terms(obs))

        def grad(a: np.ndarray) -> np.ndarray:  # ∇_a Q = −P_env (a − μ_env)
            return -np.einsum("nij,nj->ni", P_env, a - mu_env)

        return grad

    def quadratic_terms(self, obs: np.ndarray) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(V, μ, P) in env units: Q(s, a) = V − ½ (a − μ_env)ᵀ P_env (a − μ_env)."""
        with torch.no_grad():
            value, mu, P = self.policy.naf_terms(self.obs_tensor(obs))
        half = 0.5 * (self.high - self.low)
        mu_env = self.low + (mu.to(torch.float64) + 1.0) * half
        P_env = P.to(torch.float64) / (half.unsqueeze(-1) * half.unsqueeze(-2))
        return value.to(torch.float64), mu_env, P_env


class CriticVictim(Victim):
    """SAC / TD3 / DDPG: Q(s, a) from the critic(s), minimum over twin critics."""

    surrogates = ("q",)

    def _surrogate_fn(self, obs: torch.Tensor) -> SurrogateFn:
        critic = self.policy.critic

        def f(actions: torch.Tensor) -> torch.Tensor:
            a = self.scale(actions.to(torch.float64)).to(torch.float32)
            qs = torch.cat(critic(obs, a), dim=1)
            return qs.min(dim=1).values.to(torch.float64)

        return f
