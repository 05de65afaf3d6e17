"""``ThreatWrapper``: any threat of ``robust_rl.attacks`` applied to a gymnasium env, for training with any library.

The wrapper holds an ``Attack`` (the additive δ attacks, ``PRMDPAttack``/``NRMDPAttack``, ``FaultAttack``,
``CoupledAttack``; None for no threat) and runs, per step, exactly the evaluator's code
(``robust_rl.eval.evaluate``): δ = ``attack.perturb(victim, obs, a)`` on the last observation, executed =
``robust_rl.attacks.base.apply(a, δ, low, high)`` cast to the action space's dtype, then ``env.step``. No
copy of a threat lives here: the δ functions are the attacks' own. So, under the same attack (adversary,
seed) and episode seeds, a wrapped env replays the evaluator's episodes bit for bit (tested), inside SB3's
``DummyVecEnv`` and ``SubprocVecEnv`` too.

- ``row``: the evaluator slot this env plays (the attack's per-row state and, for the executed-action threats,
  per-row random stream ``SeedSequence([seed, row])``). In a VecEnv give env i ``row=i``: distinct rows draw
  independent streams; wrapped env i replays evaluator slot i. Attacks with one shared generator (random,
  MAS/LAS random starts) match the evaluator with one env (``n_envs=1``).
- ``copy=True`` (default) deep-copies the attack, so several wrapped envs built from one attack object (a
  DummyVecEnv's factories) never share state. Pass ``copy=False`` to keep a live object (e.g. an adversary
  being trained).
- ``victim``: what gradient attacks (MAS, LAS, plan) query; the executed-action threats, random, universal
  and learned attacks do not need one.
- ``info["threat"]``: this step's ``delta`` and ``executed`` action (and ``took`` under the PR-MDP).

Box action spaces only; the observation the attack sees is the wrapped env's own (raw, before any
VecNormalize outside).
"""

from __future__ import annotations

import copy as _copy
import functools
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from robust_rl.attacks.base import Attack, apply, check_positive_int
from robust_rl.errors import UserError


class ThreatWrapper(gym.Wrapper):
    """Apply ``attack`` (or none) to every action of ``env`` (module doc)."""

    def __init__(self, env: gym.Env, attack: Attack | None = None, *, victim: Any = None, row: int = 0,
                 copy: bool = True):
        super().__init__(env)
        space = env.action_space
        if not isinstance(space, gym.spaces.Box):
            raise UserError(f"ThreatWrapper needs a Box action space, got {type(space).__name__}")
        if attack is not None and not isinstance(attack, Attack):
            raise UserError(f"attack must be a robust_rl Attack or None, got {type(attack).__name__}")
        if isinstance(row, bool) or not isinstance(row, (int, np.integer)) or row < 0:
            raise UserError(f"row must be an integer >= 0, got {row!r}")
        self.attack = _copy.deepcopy(attack) if (copy and attack is not None) else attack
        self.victim, self.row = victim, int(row)
        self.rows = np.array([self.row], dtype=np.int64)
        self.low, self.high = space.low.astype(np.float64), space.high.astype(np.float64)
        self.shape, self.d = space.shape, int(np.prod(space.shape))
        if self.attack is not None:
            if self.attack.needs_simulators:
                raise UserError(f"{self.attack.name} needs look-ahead simulators, which a single wrapped env does "
                                "not offer; use random, universal, learned or the executed-action threats")
            self.attack.reset(self.row + 1, space)  # rows 0..row: this env plays row ``row``
        self._obs: np.ndarray | None = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._obs = np.asarray(obs)
        if self.attack is not None:
            self.attack.episode_start(self.rows)
        return obs, info

    def step(self, action):
        if self._obs is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        actions = np.asarray(action, dtype=np.float64).reshape(1, self.d)
        if self.attack is not None:
            delta = self.attack.perturb(self.victim, self._obs[None], actions, rows=self.rows)
        else:
            delta = np.zeros_like(actions)
        executed = apply(actions, delta, self.low, self.high)[0].astype(self.action_space.dtype)
        obs, reward, terminated, truncated, info = self.env.step(executed.reshape(self.shape))
        self._obs = np.asarray(obs)
        info = dict(info)
        info["threat"] = {"delta": delta[0], "executed": executed}
        took = getattr(self.attack, "took", None)
        if took is not None:
            info["threat"]["took"] = bool(took[self.row])
        return obs, reward, terminated, truncated, info


def make_threat_env(env_id: str, attack: Attack | None, *, victim: Any = None, row: int = 0, copy: bool = True,
                    **kwargs: Any) -> ThreatWrapper:
    """``ThreatWrapper(gymnasium.make(env_id, **kwargs), attack, ...)``."""
    return ThreatWrapper(gym.make(env_id, **kwargs), attack, victim=victim, row=row, copy=copy)


def threat_env_fns(env_id: str, attack: Attack | None, n: int, *, victim: Any = None,
                   **kwargs: Any) -> list[Callable[[], ThreatWrapper]]:
    """``n`` picklable env factories for an SB3 VecEnv (``SubprocVecEnv(threat_env_fns(...))``): env i plays
    row i, each with its own copy of ``attack``."""
    n = check_positive_int(n, "n")
    return [functools.partial(make_threat_env, env_id, attack, victim=victim, row=i, **kwargs) for i in range(n)]
