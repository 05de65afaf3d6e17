"""Exact snapshots by replay: reset with the episode's seed, then re-apply every action taken since.

This is the authors' approach (done right: the reset RNG state is recorded too). It is exact for
deterministic simulators but costs O(t) env steps per restore; ``make_env(..., snapshot="replay")``
offers it for comparison (``benchmarks/las_cost.py``) and for envs that cannot be forked.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from robust_rl.envs.inprocess import InProcessExactEnv


@dataclass(frozen=True)
class ReplaySnapshot:
    env_id: str
    reset_rng_state: dict
    seed: int | None
    options: dict | None
    actions: tuple[np.ndarray, ...]

    @property
    def elapsed_steps(self) -> int:
        return len(self.actions)


class ReplayExactEnv(InProcessExactEnv):
    exact_method = "replay"
    snapshot_type = ReplaySnapshot

    def __init__(self, env: gym.Env, env_id: str, kwargs: dict[str, Any]):
        super().__init__(env, env_id, kwargs)
        self._seed: int | None = None
        self._options: dict | None = None
        self._rng_at_reset: dict | None = None
        self._actions: list[np.ndarray] = []

    @property
    def elapsed_steps(self) -> int:
        return len(self._actions)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self._rng_at_reset = copy.deepcopy(self.env.unwrapped.np_random.bit_generator.state)
        self._seed, self._options, self._actions = seed, copy.deepcopy(options), []
        return self.env.reset(seed=seed, options=options)

    def step(self, action):
        self._actions.append(np.array(action, copy=True))
        return self.env.step(action)

    def rr_capture(self) -> ReplaySnapshot:
        if self._rng_at_reset is None:
            raise ValueError(f"{self.env_id}: capture() before the first reset(); reset the env first")
        return ReplaySnapshot(self.env_id, self._rng_at_reset, self._seed, self._options, tuple(self._actions))

    def _restore(self, snapshot: ReplaySnapshot) -> None:
        self.env.unwrapped.np_random.bit_generator.state = copy.deepcopy(snapshot.reset_rng_state)
        self.reset(seed=snapshot.seed, options=snapshot.options)
        if snapshot.seed is not None:
            self._rng_at_reset = copy.deepcopy(snapshot.reset_rng_state)
        for action in snapshot.actions:
            self.step(action)
