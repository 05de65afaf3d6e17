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
from stable_baselines3.common.policies import BasePolicy

from robust_rl.agents.gaussian_grad import GaussianGrad
from robust_rl.errors import UserError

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

    def tiled(self, k: int) -> ObsNormalizer:
        """The same statistics for k stacked observations (frame stacking concatenates along the last axis)."""
        out = object.__new__(ObsNormalizer)
        out.mean, out.std, out.clip_obs = np.tile(self.mean, k), np.tile(self.std, k), self.clip_obs
        return out


class Victim:
    """Base adapter. Subclasses set ``surrogates`` and implement ``_surrogate_fn``."""

    surrogates: tuple[str, ...] = ()

    def __init__(self, model, *, algo: str, normalizer: ObsNormalizer | None = None,
                 surrogate: str | None = None, name: str | None = None):
        space = model.action_space
        if not isinstance(space, gym.spaces.Box):
            raise UserError(f"action-space attacks need a continuous Box action space; this {algo} model has "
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
            raise UserError(f"surrogate {surrogate!r} is not available for a {algo} victim; use one of "
                             f"{', '.join(self.surrogates)}")
        self.surrogate_kind = surrogate
        # What the agent's folder says about its env (rl-zoo / Hub folders; see robust_rl.agents.folders).
        self.env_id: str | None = None
        self.env_kwargs: dict = {}
        self.obs_pipeline = None  # robust_rl.agents.obs_pipeline.ObsPipeline (time feature, frame stack)

    def make_env(self, env_id: str, **kwargs) -> gym.Env:
        """An exact env for this victim: ``robust_rl.envs.make_env`` with the env_kwargs its folder names
        (``kwargs`` win) and its observation pipeline (time feature, frame stack) around it."""
        from robust_rl.envs import make_env

        kwargs = {**self.env_kwargs, **kwargs}
        env = make_env(env_id, **kwargs)
        return env if self.obs_pipeline is None else self.obs_pipeline.wrap(env, env_id, kwargs)

    def make_gym_env(self, env_id: str, **kwargs) -> gym.Env:
        """Like ``make_env`` but a plain in-process ``gymnasium.make`` env (no snapshots), for rollouts that need
        none (fitting a universal perturbation, an adversary's training env)."""
        kwargs = {**self.env_kwargs, **kwargs}
        env = gym.make(env_id, **kwargs)
        return env if self.obs_pipeline is None else self.obs_pipeline.wrap(env, env_id, kwargs)

    # -- observations and actions ---------------------------------------------------------------------
    def prepare_obs(self, obs: np.ndarray) -> np.ndarray:
        """Shape-checked, normalised (VecNormalize statistics) float32 observations."""
        obs = np.asarray(obs)
        if obs.shape[1:] != self.observation_space.shape:
            raise UserError(f"observation shape {obs.shape[1:]} does not match the model's "
                             f"{self.observation_space.shape}; use the env the model was trained on")
        if self.normalizer is not None:
            obs = self.normalizer(obs)
        return np.asarray(obs, dtype=np.float32)

    def obs_tensor(self, obs: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(self.prepare_obs(obs))

    def scale(self, actions: torch.Tensor) -> torch.Tensor:
        """Env units -> SB3's [-1, 1] squashed units."""
        return 2.0 * (actions - self.low) / (self.high - self.low) - 1.0

    def act(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """Actions (m, d) in env units, clipped to the box. Keeps the action-independent surrogate terms of
        these states for the next ``grad_fn``/``surrogate_fn`` call on the same observations (single use),
        so an attack right after ``act`` does not run the network again."""
        actions, params = self.act_and_params(obs, deterministic)
        self._cache = (np.array(obs, copy=True), params) if params is not None else None
        return actions

    @torch.no_grad()
    def act_and_params(self, obs: np.ndarray, deterministic: bool = True) -> tuple[np.ndarray, tuple | None]:
        """(actions, params): params are this victim's per-row surrogate terms (or None)."""
        actions = self.policy._predict(self.obs_tensor(obs), deterministic=deterministic).cpu().numpy()
        return self._to_env_units(actions), None

    def _to_env_units(self, actions: np.ndarray) -> np.ndarray:
        actions = actions.reshape((-1, *self.action_space.shape)).astype(np.float64)
        if self.policy.squash_output:
            return self.low.numpy() + 0.5 * (actions + 1.0) * (self.high - self.low).numpy()
        return np.clip(actions, self.action_space.low, self.action_space.high)

    def params(self, obs: np.ndarray) -> tuple | None:
        """The surrogate terms of ``obs``: from the cache left by ``act`` on the same observations, else computed."""
        cache, self._cache = getattr(self, "_cache", None), None
        if cache is not None and cache[0].shape == np.shape(obs) and np.array_equal(cache[0], obs):
            return cache[1]
        return self._params_raw(obs)

    def _params_raw(self, obs: np.ndarray) -> tuple | None:
        return self._params(self.obs_tensor(obs))

    def _params(self, obs: torch.Tensor) -> tuple | None:
        return None

    def check_env(self, env: gym.Env, env_id: str | None = None) -> None:
        """Raise ValueError if ``env``'s spaces do not match the model's."""
        name = env_id or getattr(getattr(env, "spec", None), "id", "the env")
        if not isinstance(env.action_space, gym.spaces.Box):
            raise UserError(f"{name} has a {type(env.action_space).__name__} action space; action-space "
                             "attacks need a continuous Box action space")
        if env.observation_space.shape != self.observation_space.shape:
            raise UserError(f"model {self.name!r} expects observations of shape {self.observation_space.shape} "
                             f"but {name} gives {env.observation_space.shape}; use the env it was trained on")
        if env.action_space.shape != self.action_space.shape or not (
                np.allclose(env.action_space.low, self.action_space.low)
                and np.allclose(env.action_space.high, self.action_space.high)):
            raise UserError(f"model {self.name!r} acts in {self.action_space} but {name} expects "
                             f"{env.action_space}; use the env it was trained on")

    # -- surrogate --------------------------------------------------------------------------------------
    def surrogate_fn(self, obs: np.ndarray, params: tuple | None = None) -> SurrogateFn:
        """``f(actions (m, d) in env units, float64) -> (m,)``, differentiable; higher = better for the agent.
        ``params``: the rows' surrogate terms if already at hand (from ``act_and_params``)."""
        return self._surrogate_fn(obs, self.params(obs) if params is None else params)

    def surrogate(self, obs: np.ndarray, actions: torch.Tensor) -> torch.Tensor:
        return self.surrogate_fn(obs)(actions)

    def grad_fn(self, obs: np.ndarray, params: tuple | None = None) -> GradFn | None:
        """Closed-form ``∇_a surrogate`` as a numpy function (m, d) -> (m, d), where one exists (Gaussian
        policies without squashing, NAF); ``None`` means use autograd through ``surrogate_fn``. Tests check
        that both agree."""
        return None

    def _surrogate_fn(self, obs: np.ndarray, params: tuple | None) -> SurrogateFn:  # pragma: no cover
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name}, surrogate={self.surrogate_kind})"


class GaussianPolicyVictim(Victim):
    """PPO / A2C with a diagonal Gaussian (also gSDE, whose per-state distribution is diagonal too).
    params = (mean, std), float64 (m, d), in the distribution's own units (env units unless squashed)."""

    surrogates = ("density", "log_density")

    def __init__(self, model, *, fast: bool = True, **kwargs):
        super().__init__(model, **kwargs)
        from stable_baselines3.common.distributions import DiagGaussianDistribution

        from robust_rl.agents.fast_mlp import numpy_actor

        self._fast = None
        if fast and isinstance(self.policy.action_dist, DiagGaussianDistribution):
            self._fast = numpy_actor(self.policy)
            self._std = np.exp(self.policy.log_std.detach().cpu().numpy().astype(np.float64))

    def unit_scale_surrogate(self) -> None:
        """Score actions with σ = 1 on every dimension instead of the policy's ``log_std``.

        ``log_std`` does not change a deterministic action, yet the density surrogate of MAS and LAS reads it;
        the leaderboard (protocol 4) calls this so that an entry depends on the policy's actions only. A
        state-dependent σ (gSDE) is left as it is."""
        import torch

        log_std = getattr(self.policy, "log_std", None)
        if isinstance(log_std, torch.nn.Parameter) and not getattr(self.policy, "use_sde", False):
            with torch.no_grad():
                log_std.zero_()
            if self._fast is not None:
                self._std = np.ones_like(self._std)

    def _params_raw(self, obs: np.ndarray) -> tuple:
        if self._fast is None:
            return self._params(self.obs_tensor(obs))
        mean = self._fast(self.prepare_obs(obs))
        return mean, np.broadcast_to(self._std, mean.shape).copy()

    def _params(self, obs: torch.Tensor) -> tuple:
        from stable_baselines3.common.distributions import DiagGaussianDistribution

        policy = self.policy
        with torch.no_grad():
            if isinstance(policy.action_dist, DiagGaussianDistribution):  # fast path: no Normal object
                features = BasePolicy.extract_features(policy, obs, policy.pi_features_extractor)
                mean = policy.action_net(policy.mlp_extractor.forward_actor(features))
                std = torch.ones_like(mean) * policy.log_std.exp()
            else:
                dist = policy.get_distribution(obs).distribution
                mean, std = dist.mean, dist.stddev
        m = obs.shape[0]
        return mean.to(torch.float64).reshape(m, -1).numpy(), std.to(torch.float64).reshape(m, -1).numpy()

    @torch.no_grad()
    def act_and_params(self, obs: np.ndarray, deterministic: bool = True) -> tuple[np.ndarray, tuple | None]:
        from stable_baselines3.common.distributions import DiagGaussianDistribution

        if not isinstance(self.policy.action_dist, DiagGaussianDistribution):
            return super().act_and_params(obs, deterministic)[0], None
        mean, std = self._params_raw(obs)
        actions = mean if deterministic else mean + std * torch.randn(mean.shape, dtype=torch.float64).numpy()
        return self._to_env_units(actions), (mean, std)

    def _surrogate_fn(self, obs, params) -> SurrogateFn:
        mean, std = (torch.as_tensor(x) for x in params)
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

    def params(self, obs: np.ndarray) -> tuple | None:
        # The cache check of ``Victim.params`` with a byte comparison first (a fraction of np.array_equal's
        # cost on one row): equal bytes are the observations ``act`` saw, whose terms are the cached ones.
        cache = getattr(self, "_cache", None)
        if cache is not None and type(obs) is np.ndarray and cache[0].shape == obs.shape \
                and cache[0].dtype == obs.dtype and cache[0].tobytes() == obs.tobytes():
            self._cache = None
            return cache[1]
        return super().params(obs)

    def grad_fn(self, obs: np.ndarray, params: tuple | None = None) -> GradFn | None:
        if self.policy.squash_output:
            return None
        mean, std = self.params(obs) if params is None else params
        density = self.surrogate_kind == "density"
        return GaussianGrad(mean, *self._grad_terms(mean, std, density), density)

    def _grad_terms(self, mean, std, density: bool) -> tuple:
        """(1/σ², const, the row terms of ``GaussianGrad``) for ``grad_fn``: the last call's when ``std``
        has the same bytes (this victim's σ is state-independent: the same every step), else computed."""
        key = (std.shape, mean.shape[-1], density, std.tobytes()) \
            if type(std) is np.ndarray and std.dtype == np.float64 else None
        cached = getattr(self, "_grad_cache", None)
        if key is not None and cached is not None and cached[0] == key:
            return cached[1]
        inv_var = 1.0 / (std * std)
        const = -np.log(std).sum(-1) - 0.5 * mean.shape[-1] * np.log(2 * np.pi) if density else 0.0
        terms = (inv_var, const)
        for t in terms:
            if type(t) is np.ndarray:
                t.setflags(write=False)
        terms = (*terms, GaussianGrad.row_constants(*terms, density))
        if key is not None:
            self._grad_cache = (key, terms)
        return terms

    def gaussian_params(self, obs: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        mean, std = self._params_raw(obs)
        return torch.as_tensor(mean), torch.as_tensor(std)


class NAFVictim(Victim):
    """robust_rl's NAF double-Q agent: Q(s, a) = V(s) − ½ (a − μ)ᵀ P (a − μ) in scaled units.
    params = (V (m,), μ (m, d), P (m, d, d)), float64, scaled units."""

    surrogates = ("q",)

    def _params(self, obs: torch.Tensor) -> tuple:
        with torch.no_grad():
            value, mu, P = self.policy.naf_terms(obs)
        return tuple(t.to(torch.float64).numpy() for t in (value, mu, P))

    @torch.no_grad()
    def act_and_params(self, obs: np.ndarray, deterministic: bool = True) -> tuple[np.ndarray, tuple | None]:
        if not deterministic:  # exploration noise is a training-time device; fall back to SB3's own
            return super().act_and_params(obs, deterministic)
        params = self._params(self.obs_tensor(obs))
        return self._to_env_units(np.clip(params[1], -1.0, 1.0)), params

    def _surrogate_fn(self, obs, params) -> SurrogateFn:
        value, mu, P = (torch.as_tensor(x) for x in params)

        def f(actions: torch.Tensor) -> torch.Tensor:
            diff = self.scale(actions.to(torch.float64)) - mu
            return value - 0.5 * torch.einsum("ni,nij,nj->n", diff, P, diff)

        return f

    def grad_fn(self, obs: np.ndarray, params: tuple | None = None) -> GradFn | None:
        _value, mu_env, P_env = self._env_terms(self.params(obs) if params is None else params)

        def grad(a: np.ndarray) -> np.ndarray:  # ∇_a Q = −P_env (a − μ_env)
            return -np.einsum("nij,nj->ni", P_env, a - mu_env)

        return grad

    def _env_terms(self, params):
        value, mu, P = params
        half = 0.5 * (self.high - self.low).numpy()
        mu_env = self.low.numpy() + (mu + 1.0) * half
        return value, mu_env, P / (half[:, None] * half[None, :])

    def quadratic_terms(self, obs: np.ndarray) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(V, μ, P) in env units: Q(s, a) = V − ½ (a − μ_env)ᵀ P_env (a − μ_env)."""
        return tuple(torch.as_tensor(x) for x in self._env_terms(self._params(self.obs_tensor(obs))))


class CriticVictim(Victim):
    """SAC / TD3 / DDPG: Q(s, a) from the critic(s), minimum over twin critics."""

    surrogates = ("q",)

    def _surrogate_fn(self, obs, params) -> SurrogateFn:
        critic = self.policy.critic
        obs = self.obs_tensor(obs)

        def f(actions: torch.Tensor) -> torch.Tensor:
            a = self.scale(actions.to(torch.float64)).to(torch.float32)
            return self._q(critic(obs, a)).to(torch.float64)

        return f

    @staticmethod
    def _q(out) -> torch.Tensor:
        """Q per row from what the critic returned: the minimum over the twin critics' (n, 1) outputs."""
        return torch.cat(out, dim=1).min(dim=1).values


class QuantileCriticVictim(CriticVictim):
    """sb3-contrib's TQC: its critics give quantiles (n, n_critics, n_quantiles) of the return of (s, a); the
    surrogate is their mean over quantiles and critics, the Q that TQC's own actor maximises."""

    @staticmethod
    def _q(out) -> torch.Tensor:
        """The mean over critics and quantiles of the (n, n_critics, n_quantiles) output."""
        return out.mean(dim=(1, 2))
