"""Memory for the policy: the previous *executed* action appended to the observation.

Under an action-space attack the env executes clip(a + δ, low, high), not the agent's a. Seeing what was
executed last step lets a policy infer δ. ``PrevActionEnv`` appends the last action the
env received, clipped to the action box (the executed action, whatever perturbed it upstream: the
in-loop ``AdversarialActionVecEnv`` and the evaluator both hand the env the perturbed, clipped action), and
zeros at an episode start. Observation: concat(obs, a_exec_{t-1}); its Box bounds are the obs bounds then
the action bounds.

It is an exact layer (``rr_capture``/``rr_restore``/``rr_fork``, as ``PipelineEnv``): a snapshot carries the
inner env's snapshot plus the last action, so look-ahead attacks that roll out through this layer (LAS's
forked/virtual steps, the planner's forks) see the same observations as the real episode. Not covered:
rollouts that run inside an env server with the victim's numpy forward (hybrid LunarLander LAS's served
nominal rollouts) — those use the raw env observation, so attack a memory agent on LunarLander with the
in-process paths or with attacks that need no look-ahead (universal, random, learned).

``PrevActionPipeline`` is the duck-typed ``obs_pipeline`` of a ``Victim`` (its ``wrap(env, env_id, kwargs)``):
set ``victim.obs_pipeline = PrevActionPipeline(victim.obs_pipeline)`` and ``evaluate``/attacks build wrapped
envs. On plain gymnasium envs (no snapshots) it is a plain wrapper.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from robust_rl.envs.snapshot import VirtualRolloutMixin, capture, exact_layer, fork, restore
from robust_rl.errors import UserError


def _spaces(obs_space, act_space) -> gym.spaces.Box:
    if not isinstance(obs_space, gym.spaces.Box) or len(obs_space.shape) != 1:
        raise UserError(f"prev_action needs a 1-D Box observation space, got {obs_space}")
    if not isinstance(act_space, gym.spaces.Box):
        raise UserError(f"prev_action needs a Box action space, got {act_space}")
    low = np.concatenate([obs_space.low, act_space.low.reshape(-1)]).astype(obs_space.dtype)
    high = np.concatenate([obs_space.high, act_space.high.reshape(-1)]).astype(obs_space.dtype)
    return gym.spaces.Box(low, high, dtype=obs_space.dtype)


class PrevActionEnv(VirtualRolloutMixin, gym.Wrapper):
    """concat(obs, last executed action clipped to the box; zeros after reset). Exact when the inner env is."""

    appends_action = True  # closed_loop's pooled MuJoCo rollouts rebuild this layer's observations themselves

    def __init__(self, env: gym.Env, _space=None):
        super().__init__(env)
        self.observation_space = _space if _space is not None else _spaces(env.observation_space, env.action_space)
        self._low = np.asarray(env.action_space.low, np.float64).reshape(-1)
        self._high = np.asarray(env.action_space.high, np.float64).reshape(-1)
        self._last = np.zeros(self._low.size)
        self._dtype = self.observation_space.dtype
        if hasattr(env, "step_async"):  # env servers: let the evaluator step them concurrently
            self.step_async = self._step_async
            self.step_wait = lambda: self._after(env.step_wait())

    @property
    def exact_method(self):
        return exact_layer(self.env).exact_method

    @property
    def last_action(self) -> np.ndarray:
        return self._last.copy()

    def _observe(self, obs) -> np.ndarray:
        return np.concatenate([np.asarray(obs, dtype=self._dtype).reshape(-1), self._last.astype(self._dtype)])

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._last = np.zeros(self._low.size)
        return self._observe(obs), info

    def _record(self, action) -> None:
        self._last = np.clip(np.asarray(action, dtype=np.float64).reshape(-1), self._low, self._high)

    def step(self, action):
        self._record(action)
        return self._after(self.env.step(action))

    def _step_async(self, action):
        self._record(action)
        self.env.step_async(action)

    def _after(self, result):
        obs, reward, terminated, truncated, info = result
        return self._observe(obs), reward, terminated, truncated, info

    # -- exact snapshots ----------------------------------------------------------------------------------------
    def rr_capture(self):
        return ("prev_action", capture(self.env), self._last.copy())

    def rr_restore(self, snapshot) -> None:
        if not (isinstance(snapshot, tuple) and len(snapshot) == 3 and snapshot[0] == "prev_action"):
            raise ValueError("cannot restore this snapshot into a prev_action env; capture it from an env with "
                             "the same wrapper (PrevActionEnv)")
        restore(self.env, snapshot[1])
        self._last = np.array(snapshot[2], dtype=np.float64)

    def rr_fork(self) -> PrevActionEnv:
        copy = PrevActionEnv(fork(self.env), _space=self.observation_space)
        copy._last = self._last.copy()
        return copy


class PrevActionPipeline:
    """A victim's ``obs_pipeline`` that adds ``PrevActionEnv`` outside an optional inner pipeline."""

    active = True

    def __init__(self, inner=None):
        self.inner = inner

    def wrap(self, env: gym.Env, env_id: str, env_kwargs: dict | None = None) -> gym.Env:
        if self.inner is not None:
            env = self.inner.wrap(env, env_id, env_kwargs)
        return PrevActionEnv(env)
