"""The observation pipeline of an rl-zoo agent, reproduced on exact envs: time feature and frame stacking.

rl_zoo3 evaluates an agent on ``VecFrameStack(VecNormalize(TimeFeatureWrapper(env)))``. The victim applies
the VecNormalize statistics itself (it takes raw observations), so the env side is ``PipelineEnv``: the
time feature (sb3_contrib's ``TimeFeatureWrapper``: 1 − t / max_steps appended, or 1.0 in test mode) and
the stack of the last k observations (SB3's ``VecFrameStack`` for 1-D observations: concatenated along
the last axis, newest last). VecFrameStack pads a fresh episode with zeros *after* normalisation; here the
stack holds raw observations, so it pads with the statistics' mean, which normalises to exactly 0.

``PipelineEnv`` is itself an exact layer: ``capture``/``restore``/``fork`` carry the inner env's snapshot plus
the step counter and the stack, so look-ahead attacks see the same observations as the real episode.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from robust_rl.envs.snapshot import VirtualRolloutMixin, capture, exact_layer, fork, restore
from robust_rl.errors import UserError


@dataclass(frozen=True)
class ObsPipeline:
    """time_feature: TimeFeatureWrapper kwargs (max_steps, test_mode) or None; frame_stack: k (0 = off);
    pad: the raw values a fresh stack starts with (the normaliser's mean; None = zeros)."""

    time_feature: dict | None = None
    frame_stack: int = 0
    pad: np.ndarray | None = None

    @property
    def active(self) -> bool:
        return self.time_feature is not None or self.frame_stack > 0

    def max_steps(self, env_id: str, env_kwargs: dict | None) -> int:
        """As TimeFeatureWrapper reads it: the env's TimeLimit if any, else the ``max_steps`` option (1000)."""
        limit = (env_kwargs or {}).get("max_episode_steps")
        if limit is None:
            limit = gym.spec(env_id).max_episode_steps
        return int(limit if limit is not None else (self.time_feature or {}).get("max_steps", 1000))

    def wrap(self, env: gym.Env, env_id: str, env_kwargs: dict | None = None) -> gym.Env:
        return PipelineEnv(env, self, self.max_steps(env_id, env_kwargs)) if self.active else env


class PipelineEnv(VirtualRolloutMixin, gym.Wrapper):
    """Time feature and frame stack over an exact env (see the module docstring)."""

    exact_method = property(lambda self: exact_layer(self.env).exact_method)

    def __init__(self, env: gym.Env, pipeline: ObsPipeline, max_steps: int, _spaces=None):
        super().__init__(env)
        self.pipeline, self.max_steps = pipeline, int(max_steps)
        self._tf = pipeline.time_feature is not None
        self._test_mode = bool((pipeline.time_feature or {}).get("test_mode", False))
        self._k = int(pipeline.frame_stack)
        self._t = 0
        self._stack: np.ndarray | None = None
        if _spaces is None:
            _spaces = self._make_spaces(env.observation_space)
        self._inner_dtype, self.observation_space = _spaces
        if hasattr(env, "step_async"):  # env servers: let the evaluator step them concurrently
            self.step_async = env.step_async
            self.step_wait = lambda: self._after_step(env.step_wait())

    def _make_spaces(self, space):
        if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
            raise UserError(f"time feature / frame stacking need a 1-D Box observation space, got {space}")
        dtype = space.dtype
        low, high = space.low, space.high
        if self._tf:
            low = np.concatenate((low, [0.0])).astype(dtype)
            high = np.concatenate((high, [1.0])).astype(dtype)
        self._d = low.shape[0]
        if self._k:
            pad = self.pipeline.pad
            if pad is not None and np.shape(pad) != (self._d,):
                raise UserError(f"normalisation statistics of shape {np.shape(pad)} do not fit the observations "
                                 f"({self._d},) before frame stacking")
            low, high = np.repeat(low, self._k), np.repeat(high, self._k)
            return dtype, gym.spaces.Box(low.astype(np.float64), high.astype(np.float64), dtype=np.float64)
        return dtype, gym.spaces.Box(low, high, dtype=dtype)

    # -- the transform ---------------------------------------------------------------------------------------
    def _observe(self, obs: np.ndarray, fresh: bool) -> np.ndarray:
        if self._tf:
            feature = 1.0 if self._test_mode else 1 - (self._t / self.max_steps)
            obs = np.append(obs, np.array(feature, dtype=self._inner_dtype))
        if not self._k:
            return obs
        d = self._d
        if fresh:
            pad = self.pipeline.pad
            self._stack = np.tile(np.asarray(pad, dtype=np.float64), self._k) if pad is not None \
                else np.zeros(d * self._k)
        else:
            self._stack = np.roll(self._stack, -d)
        self._stack[-d:] = obs
        return self._stack.copy()

    def reset(self, **kwargs):
        self._t = 0
        obs, info = self.env.reset(**kwargs)
        return self._observe(obs, fresh=True), info

    def step(self, action):
        return self._after_step(self.env.step(action))

    def _after_step(self, result):
        obs, reward, terminated, truncated, info = result
        self._t += 1
        return self._observe(obs, fresh=False), reward, terminated, truncated, info

    # -- exact snapshots ----------------------------------------------------------------------------------------
    def rr_capture(self):
        stack = None if self._stack is None else self._stack.copy()
        return ("pipeline", capture(self.env), self._t, stack)

    def rr_restore(self, snapshot) -> None:
        if not (isinstance(snapshot, tuple) and len(snapshot) == 4 and snapshot[0] == "pipeline"):
            raise ValueError("cannot restore this snapshot into an env with a time feature / frame stack; capture "
                             "it from an env built by the same victim's make_env")
        _tag, inner, t, stack = snapshot
        restore(self.env, inner)
        self._t = int(t)
        self._stack = None if stack is None else stack.copy()

    def rr_fork(self) -> PipelineEnv:
        copy = PipelineEnv(fork(self.env), self.pipeline, self.max_steps,
                           _spaces=(self._inner_dtype, self.observation_space))
        copy._d = self._d
        copy._t = self._t
        copy._stack = None if self._stack is None else self._stack.copy()
        return copy
