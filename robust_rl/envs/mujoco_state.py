"""Exact in-process snapshots of gymnasium MuJoCo envs.

A snapshot is MuJoCo's full integration state (``mj_getState(..., mjSTATE_INTEGRATION)``: time, qpos, qvel,
act, warm-start accelerations, controls, applied forces, mocap, user data, plugin state — everything
``mj_step`` reads) plus the Python-side state that gymnasium keeps around it: the env's RNG, the
TimeLimit step counter and the OrderEnforcing flag. ``copy.deepcopy`` of such an env silently diverges;
this does not (tests check bit-identical trajectories). Capture and restore cost microseconds.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from robust_rl.envs.inprocess import InProcessExactEnv


def _state_spec():
    import mujoco

    return mujoco.mjtState.mjSTATE_INTEGRATION


@dataclass(frozen=True)
class MujocoSnapshot:
    env_id: str
    physics: np.ndarray
    rng_state: dict
    wrapper_state: tuple[tuple[str, str, Any], ...]  # (wrapper class, attribute, value)

    @property
    def elapsed_steps(self) -> int:
        for _cls, attr, value in self.wrapper_state:
            if attr == "_elapsed_steps":
                return int(value or 0)
        return 0


# Mutable Python state of the standard wrappers that changes while an episode runs.
_WRAPPER_ATTRS = {
    "TimeLimit": ("_elapsed_steps",),
    "OrderEnforcing": ("_has_reset",),
}


def _wrappers(env: gym.Env):
    layer = env
    while isinstance(layer, gym.Wrapper):
        yield layer
        layer = layer.env


def capture_mujoco(env: gym.Env, env_id: str) -> MujocoSnapshot:
    import mujoco

    base = env.unwrapped
    spec = _state_spec()
    state = np.empty(mujoco.mj_stateSize(base.model, spec), dtype=np.float64)
    mujoco.mj_getState(base.model, base.data, state, spec)
    wrapper_state = tuple(
        (type(w).__name__, attr, getattr(w, attr))
        for w in _wrappers(env)
        for attr in _WRAPPER_ATTRS.get(type(w).__name__, ())
    )
    # The getter builds a fresh dict each call and the setter copies values in: no deepcopy needed either way.
    return MujocoSnapshot(env_id, state, base.np_random.bit_generator.state, wrapper_state)


def restore_mujoco(env: gym.Env, snap: MujocoSnapshot) -> None:
    import mujoco

    base = env.unwrapped
    spec = _state_spec()
    if snap.physics.shape[0] != mujoco.mj_stateSize(base.model, spec):
        raise ValueError(f"snapshot of {snap.env_id!r} does not fit this env's MuJoCo model "
                         f"({snap.physics.shape[0]} state values); restore into an env of the same id")
    mujoco.mj_setState(base.model, base.data, snap.physics, spec)
    mujoco.mj_forward(base.model, base.data)  # derived quantities (positions, contacts) consistent again
    base.np_random.bit_generator.state = snap.rng_state
    by_class = {}
    for cls, attr, value in snap.wrapper_state:
        by_class.setdefault(cls, []).append((attr, value))
    for w in _wrappers(env):
        for attr, value in by_class.get(type(w).__name__, ()):
            setattr(w, attr, value)


class MujocoExactEnv(InProcessExactEnv):
    """Outermost wrapper that ``make_env`` puts on MuJoCo envs: adds exact capture/restore/fork."""

    exact_method = "mujoco"
    snapshot_type = MujocoSnapshot

    @property
    def elapsed_steps(self) -> int:
        for w in _wrappers(self.env):
            if hasattr(w, "_elapsed_steps"):
                return int(w._elapsed_steps or 0)
        return 0

    def rr_capture(self) -> MujocoSnapshot:
        return capture_mujoco(self.env, self.env_id)

    def _restore(self, snapshot: MujocoSnapshot) -> None:
        restore_mujoco(self.env, snapshot)

    def _prepare_spare(self) -> None:
        self.reset(seed=0)  # initialise the wrappers' bookkeeping; the restore overwrites the rest
