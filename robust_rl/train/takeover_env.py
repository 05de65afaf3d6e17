"""``TakeoverEnv``: the ā adversary's MDP against a frozen victim under PR-MDP or NR-MDP, as a gymnasium env.

With the victim π frozen, the adversary observes ``takeover_observation(s_t, clip(π(s_t)), α)`` (the raw env
observation, the agent's action as the env would execute it, α; ``robust_rl.attacks.takeover_learned``, the
function the loaded adversary uses) and acts with u ∈ [−1, 1]^d. What is executed is decided by the attack
classes themselves: each step runs ``PRMDPAttack`` / ``NRMDPAttack`` (``robust_rl.attacks.takeover``) with a
``PolicyAdversary(units="unit")`` whose policy is this step's u, so the takeover coin (PR-MDP: ā replaces a
with probability α) or the mix (NR-MDP: (1 − α)a + αā), the map of u to the box and the exact executed action
are the evaluation's. Reward: minus the env reward (no shaping); the episode ends with the victim's.

α-conditioned: each episode draws α from ``alphas`` (its own seeded stream) unless ``reset(options={"alpha": α})``
forces it. Episode seeds: episode k of stream ``seed`` is ``training_seeds(seed, k + 1)[k]`` (in [2^31, 2^32),
disjoint from evaluation seeds); ``reset(options={"episode_seed": s})`` forces one. The attack's own generator
(the coin, a per-row stream) is re-seeded from the episode seed at every reset.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from robust_rl.attacks.base import apply, check_actions
from robust_rl.attacks.executed import check_fraction
from robust_rl.attacks.takeover import TAKEOVERS, PolicyAdversary
from robust_rl.attacks.takeover_learned import takeover_observation
from robust_rl.errors import UserError
from robust_rl.train.adversary_env import TRAIN_SEED_BASE

__all__ = ["FrozenVictimEnv", "TakeoverEnv", "check_alphas"]


def check_alphas(alphas, kind: str) -> tuple[float, ...]:
    """A non-empty tuple of α in [0, 1] for ``kind`` ("pr-mdp" or "nr-mdp"), else a one-line UserError."""
    if kind not in TAKEOVERS:
        raise UserError(f"kind {kind!r} has no ā adversary; use {' or '.join(TAKEOVERS)}")
    alphas = (alphas,) if np.isscalar(alphas) else tuple(alphas)
    if not alphas:
        raise UserError("the ā adversary needs at least one α, e.g. alphas=(0.1,)")
    return tuple(check_fraction(a, "alpha") for a in alphas)


class FrozenVictimEnv(gym.Env):
    """The common part of the adversaries' MDPs against a frozen victim (``TakeoverEnv``, and the fault trigger's
    ``robust_rl.train.fault_adversary.FaultOnsetEnv``): the victim's own env, the victim's action at each state,
    and one real step under ``self.attack`` (an ``Attack`` whose adversary input the subclass sets first)."""

    metadata = {"render_modes": []}

    def _bind(self, env, victim, *, deterministic_victim: bool, env_kwargs) -> None:
        self.env = victim.make_gym_env(env, **(env_kwargs or {})) if isinstance(env, str) else env
        self.env_id = env if isinstance(env, str) else getattr(getattr(env, "spec", None), "id", None)
        victim.check_env(self.env, self.env_id)
        self.victim, self.deterministic_victim = victim, bool(deterministic_victim)
        space = self.env.action_space
        self.low, self.high = space.low.astype(np.float64), space.high.astype(np.float64)
        self.action_dim = int(np.prod(space.shape))
        self._obs = self._nominal = None

    def _act(self) -> None:
        self._nominal = np.asarray(self.victim.act(self._obs[None], deterministic=self.deterministic_victim),
                                   dtype=np.float64)
        check_actions(self._nominal, getattr(self.victim, "name", None) or type(self.victim).__name__,
                      lambda _i: (self._t, self._episode_seed))

    def _real_step(self):
        """One real step with ``self.attack``'s executed action; returns the env's (reward, terminated, truncated,
        info, executed) and moves to the next state (its victim action included)."""
        delta = self.attack.perturb(self.victim, self._obs[None], self._nominal, rows=np.array([0]))
        executed = apply(self._nominal, delta, self.low, self.high)
        obs, reward, terminated, truncated, info = self.env.step(executed[0].astype(self.env.action_space.dtype))
        self._obs = np.asarray(obs)
        self._t += 1
        self._act()
        return float(reward), bool(terminated), bool(truncated), info, executed[0]

    def close(self):
        self.env.close()


class TakeoverEnv(FrozenVictimEnv):
    """The adversary's MDP (module doc): the victim's own env, the frozen victim, the takeover kind and α grid."""

    def __init__(self, env, victim, *, kind: str, alphas, seed: int = 0, deterministic_victim: bool = True,
                 env_kwargs=None):
        self.alphas = check_alphas(alphas, kind)
        self.kind = kind
        self._bind(env, victim, deterministic_victim=deterministic_victim, env_kwargs=env_kwargs)
        self._u = np.zeros((1, self.action_dim))
        self.attack = TAKEOVERS[kind](alpha=self.alphas[0], adversary=PolicyAdversary(self._given, units="unit"),
                                      seed=0)
        n = int(np.prod(self.env.observation_space.shape)) + self.action_dim + 1
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (n,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (self.action_dim,), np.float32)
        self._streams(seed)

    def _given(self, obs, actions):  # the policy PolicyAdversary calls: this step's u
        return self._u

    def _streams(self, seed: int) -> None:
        self._seeds = np.random.default_rng([int(seed), 0xADE5])  # training_seeds(seed, n), one draw an episode
        self._alpha_rng = np.random.default_rng([int(seed), 0xA1FA])
        self.seed_value = int(seed)

    def _observe(self) -> np.ndarray:
        return takeover_observation(self._obs[None], np.clip(self._nominal, self.low, self.high), self.alpha)[0]

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._streams(seed)
        options = options or {}
        episode_seed = int(options["episode_seed"]) if "episode_seed" in options else \
            TRAIN_SEED_BASE + int(self._seeds.integers(0, 2**31))
        alpha = options.get("alpha")
        if alpha is None:
            alpha = self.alphas[int(self._alpha_rng.integers(len(self.alphas)))] if len(self.alphas) > 1 \
                else self.alphas[0]
        self.alpha = check_fraction(alpha, "alpha")
        self.attack.budget, self.attack.seed = self.alpha, episode_seed  # the coin's stream: this episode's
        self.attack.rng = np.random.default_rng(episode_seed)  # (the rows' streams follow the attack's generator)
        self.attack.reset(1, self.env.action_space)
        obs, info = self.env.reset(seed=episode_seed)
        self._obs, self._episode_seed, self._t = np.asarray(obs), episode_seed, 0
        self._act()
        return self._observe(), {**info, "episode_seed": episode_seed, "alpha": self.alpha}

    def step(self, action):
        self._u = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0).reshape(1, -1)
        reward, terminated, truncated, info, executed = self._real_step()
        took = bool(self.attack.took[0]) if hasattr(self.attack, "took") else True
        info = {**info, "victim_reward": reward, "alpha": self.alpha, "took": took,
                "abar": self.attack.last_adversary[0].copy(), "executed": executed}
        return self._observe(), -reward, terminated, truncated, info
