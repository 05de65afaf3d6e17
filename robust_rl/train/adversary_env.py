"""``AdversaryEnv``: the attacker's MDP against a frozen victim (NR-MDP / SA-MDP), as a gymnasium env.

With the victim π frozen, the attacker observes (s_t, π(s_t), B_rem / B, h / H [, B / budget_scale]) — built
by ``robust_rl.attacks.learned.adversary_observation``, the same function the attack uses — and acts with a
raw u ∈ [-1, 1]^d. δ_t = P_cap(B·u) goes through the ``Attack`` base's projection and charge (a
``WindowedProposal``), so every window's ℓ_{p_t} norm of per-step ℓ_{p_s} norms is ≤ B (per-step mode: every
‖δ_t‖_{p_s} ≤ b). The env steps clip(π(s_t) + δ_t, low, high).

Reward: **minus the env reward**, r_adv = −r_t, so the adversary's return is minus the victim's return (no
shaping). The episode ends when the victim's episode ends (terminated or truncated).

Budget-conditioned (``budgets`` with more than one value, or ``conditioned=True``): each episode draws B from
``budgets`` (seeded) and the observation carries B / budget_scale (default: the largest budget), so one
adversary serves a whole budget curve. ``reset(options={"budget": B})`` forces B.

Episode seeds: drawn from ``SeedSequence([seed, 0xADE5])`` in [2^31, 2^32), disjoint by construction from the
evaluator's seeds (``robust_rl.eval.evaluate.episode_seeds`` gives values below 2^31 − 1).
``info``: victim_reward, budget, delta (projected), executed_delta, remaining (window budget left after it).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from robust_rl.attacks.base import apply, check_actions, check_budget
from robust_rl.attacks.learned import WindowedProposal
from robust_rl.errors import UserError

TRAIN_SEED_BASE = 2**31


class _GivenU(WindowedProposal):
    """The windowed proposal with u supplied from outside (the PPO learner's action)."""

    name = "adversary-env"

    def set_u(self, u: np.ndarray) -> None:
        self._u = np.asarray(u, dtype=np.float64).reshape(1, -1)

    def _raw(self, x, rows):
        return np.broadcast_to(self._u, (len(rows), self._u.shape[-1]))

    def _perturb(self, victim, obs, actions, rows, sims):  # the env built the observation already
        self._refresh_windows(rows)
        u = np.broadcast_to(np.clip(self._u, -1.0, 1.0), (len(rows), self._u.shape[-1]))
        return (self.budget * self.scale) * u


def training_seeds(seed: int, n: int) -> np.ndarray:
    """The first ``n`` training episode seeds of stream ``seed`` (all in [2^31, 2^32))."""
    rng = np.random.default_rng([int(seed), 0xADE5])
    return TRAIN_SEED_BASE + rng.integers(0, 2**31, size=n)


class AdversaryEnv(gym.Env):
    """The attacker's MDP: holds the env, the frozen victim (which normalises its own observations) and the
    threat model (window budget(s) B, horizon H, spatial/temporal norms, or a per-step cap)."""

    metadata = {"render_modes": []}

    def __init__(self, env, victim, *, budgets, horizon: int = 5, spatial="l2", temporal="l2",
                 per_step: bool = False, conditioned: bool | None = None, budget_scale: float | None = None,
                 relative: bool = False, seed: int = 0, deterministic_victim: bool = True, env_kwargs=None):
        budgets = (budgets,) if np.isscalar(budgets) else tuple(budgets)
        if not budgets:
            raise UserError("AdversaryEnv needs at least one budget, e.g. budgets=(0.5,)")
        self.budgets = tuple(check_budget(b) for b in budgets)
        self.conditioned = len(self.budgets) > 1 if conditioned is None else bool(conditioned)
        self.budget_scale = (float(budget_scale) if budget_scale else max(max(self.budgets), 1e-12)) \
            if self.conditioned else None
        # the victim's own env (its folder's env kwargs and observation pipeline, e.g. a memory agent's previous
        # action), as evaluate builds it
        self.env = victim.make_gym_env(env, **(env_kwargs or {})) if isinstance(env, str) else env
        self.env_id = env if isinstance(env, str) else getattr(getattr(env, "spec", None), "id", None)
        victim.check_env(self.env, self.env_id)
        self.victim = victim
        self.deterministic_victim = bool(deterministic_victim)
        space = self.env.action_space
        self.low, self.high = space.low.astype(np.float64), space.high.astype(np.float64)
        self.attack = _GivenU(budget=self.budgets[0], horizon=horizon, spatial_p=spatial, temporal_p=temporal,
                              per_step=per_step, budget_scale=self.budget_scale, relative=relative, seed=seed)
        self.attack.reset(1, space)
        self.action_dim = int(np.prod(space.shape))
        obs_dim = int(np.prod(self.env.observation_space.shape))
        n = obs_dim + self.action_dim + 2 + (1 if self.conditioned else 0)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (n,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (self.action_dim,), np.float32)
        self._seed_stream(seed)
        self._obs = self._nominal = None

    def _seed_stream(self, seed: int) -> None:
        self._rng = np.random.default_rng([int(seed), 0xADE5])
        self.seed_value = int(seed)

    def _observe(self) -> np.ndarray:
        return self.attack.observe(self._obs[None], self._nominal, np.array([0]))[0]

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._seed_stream(seed)
        options = options or {}
        episode_seed = int(options["episode_seed"]) if "episode_seed" in options else \
            TRAIN_SEED_BASE + int(self._rng.integers(0, 2**31))
        budget = options.get("budget")
        if budget is None:
            budget = self.budgets[int(self._rng.integers(len(self.budgets)))] if self.conditioned else self.budgets[0]
        self.attack.budget = check_budget(budget)
        self.attack.episode_start(np.array([0]))
        obs, info = self.env.reset(seed=episode_seed)
        self._obs = np.asarray(obs)
        self._episode_seed, self._t = episode_seed, 0
        self._act()
        return self._observe(), {**info, "episode_seed": episode_seed, "budget": self.attack.budget}

    def _act(self) -> None:
        """The victim's nominal action on the current observation; a NaN or inf one stops training here."""
        self._nominal = self.victim.act(self._obs[None], deterministic=self.deterministic_victim)
        check_actions(self._nominal, getattr(self.victim, "name", None) or type(self.victim).__name__,
                      lambda _i: (self._t, self._episode_seed))

    def step(self, action):
        self.attack.set_u(np.clip(action, -1.0, 1.0))
        delta = self.attack.perturb(self.victim, self._obs[None], self._nominal, rows=np.array([0]))
        executed = apply(self._nominal, delta, self.low, self.high)
        obs, reward, terminated, truncated, info = self.env.step(executed[0].astype(self.env.action_space.dtype))
        self._obs = np.asarray(obs)
        info = {**info, "victim_reward": float(reward), "budget": self.attack.budget, "delta": delta[0],
                "executed_delta": executed[0] - self._nominal[0], "remaining": float(self.attack.remaining[0])}
        self._t += 1
        self._act()
        return self._observe(), -float(reward), bool(terminated), bool(truncated), info

    def close(self):
        self.env.close()
