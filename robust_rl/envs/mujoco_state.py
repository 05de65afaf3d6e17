"""Exact in-process snapshots of gymnasium MuJoCo envs.

A snapshot is a full copy of the env's ``mjData`` (``mj_copyData``) plus the Python-side state that
gymnasium keeps around it: the env's RNG, the TimeLimit step counter and the OrderEnforcing flag.

Why all of ``mjData`` and not only the integration state (``mj_getState(..., mjSTATE_INTEGRATION)``
followed by ``mj_forward``): after ``mj_step`` the derived fields (``xpos``, ``xipos``, ``cinert``,
``cvel``, ``cfrc_ext``, sensors, contacts) describe the configuration *before* the last integration
step, while ``qpos``/``qvel`` are already the new ones. Envs read those stale fields: Ant's reward takes
its torso's ``xpos`` before stepping, Humanoid its centre of mass from ``xipos``, Reacher-v4 its
fingertip. ``mj_forward`` recomputes them from the new ``qpos``, so a restored Ant returns rewards off by
up to 1e-2 while its observations look identical. Copying the whole of ``mjData`` (buffer and the used
part of the arena: warm-start, contacts, constraint forces) restores them as the step left them, which
makes every env gymnasium registers bit-exact (``tests/test_snapshots.py`` runs over its registry).

``copy.deepcopy`` of such an env silently diverges; this does not. Capture and restore cost a few
microseconds of copying: the ``mjData`` buffers that hold snapshots are pooled per model layout and handed
back when a snapshot is garbage collected, because allocating one costs milliseconds.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from robust_rl.envs.inprocess import InProcessExactEnv

# Mutable Python state of the standard wrappers that changes while an episode runs.
_WRAPPER_ATTRS = {
    "TimeLimit": ("_elapsed_steps",),
    "OrderEnforcing": ("_has_reset",),
}
_POOL_MAX = 256  # spare mjData buffers kept per model layout
_POOLS: dict[tuple, list] = {}


def _layout(model, data) -> tuple:
    """What must agree for one mjData to be copied into another."""
    return (model.nq, model.nv, model.na, model.nu, model.nbody, model.nsensordata, data.nbuffer, data.narena)


class MujocoSnapshot:
    """Immutable: the copied ``mjData`` is private (``copy``/``deepcopy`` return the snapshot itself)."""

    __slots__ = ("env_id", "_data", "_layout", "rng_state", "np_random_seed", "wrapper_state")

    def __init__(self, env_id: str, data, layout: tuple, rng_state: dict, np_random_seed,
                 wrapper_state: tuple[tuple[str, str, Any], ...]):
        self.env_id = env_id
        self._data = data
        self._layout = layout
        self.rng_state = rng_state
        self.np_random_seed = np_random_seed
        self.wrapper_state = wrapper_state  # (wrapper class, attribute, value)

    @property
    def time(self) -> float:
        return float(self._data.time)

    @property
    def elapsed_steps(self) -> int:
        for _cls, attr, value in self.wrapper_state:
            if attr == "_elapsed_steps":
                return int(value or 0)
        return 0

    def __copy__(self):
        return self

    def __deepcopy__(self, memo):
        return self

    def __reduce__(self):  # pickles carry their own mjData (no pool)
        return (MujocoSnapshot, (self.env_id, self._data, self._layout, self.rng_state, self.np_random_seed,
                                 self.wrapper_state))

    def __del__(self):
        try:
            pool = _POOLS.setdefault(self._layout, [])
            if len(pool) < _POOL_MAX:
                pool.append(self._data)
        except Exception:  # interpreter shutdown  # pragma: no cover
            pass


def _wrappers(env: gym.Env):
    layer = env
    while isinstance(layer, gym.Wrapper):
        yield layer
        layer = layer.env


def _cached(env: gym.Env) -> tuple[tuple, list, list]:
    """(model layout, wrappers with state to snapshot, all wrappers) of ``env``, computed once per env: neither
    the model nor the wrapper stack changes while an env lives."""
    cache = env.__dict__.get("_rr_snapshot_cache")
    if cache is None:
        base = env.unwrapped
        layers = list(_wrappers(env))
        stateful = [(w, type(w).__name__, attr) for w in layers for attr in _WRAPPER_ATTRS.get(type(w).__name__, ())]
        cache = env.__dict__["_rr_snapshot_cache"] = (_layout(base.model, base.data), stateful, layers)
    return cache


def _never_reset(layers) -> bool:
    for w in layers:
        name = type(w).__name__
        if (name == "OrderEnforcing" and not w._has_reset) or (name == "PassiveEnvChecker" and not w.checked_reset):
            return True
    return False


def capture_mujoco(env: gym.Env, env_id: str) -> MujocoSnapshot:
    import mujoco

    base = env.unwrapped
    layout, stateful, _ = _cached(env)
    pool = _POOLS.get(layout)
    data = pool.pop() if pool else mujoco.MjData(base.model)
    mujoco.mj_copyData(data, base.model, base.data)
    wrapper_state = tuple((cls, attr, getattr(w, attr)) for w, cls, attr in stateful)
    # The getter builds a fresh dict each call and the setter copies values in: no deepcopy needed either way.
    return MujocoSnapshot(env_id, data, layout, base.np_random.bit_generator.state,
                          getattr(base, "_np_random_seed", None), wrapper_state)


def restore_mujoco(env: gym.Env, snap: MujocoSnapshot) -> None:
    import mujoco

    base = env.unwrapped
    layout, stateful, layers = _cached(env)
    if snap._layout != layout:
        raise ValueError(f"snapshot of {snap.env_id!r} does not fit this env's MuJoCo model (another layout: "
                         f"{snap._layout[:6]} vs {layout[:6]}); restore into an env made with the same id and "
                         f"keyword arguments")
    if _never_reset(layers):
        # gymnasium's wrappers (PassiveEnvChecker, OrderEnforcing) need a first reset before a step; the
        # restore below overwrites everything that reset sets.
        env.reset(seed=0)
    mujoco.mj_copyData(base.data, base.model, snap._data)
    base.np_random.bit_generator.state = snap.rng_state
    if hasattr(base, "_np_random_seed"):
        base._np_random_seed = snap.np_random_seed
    if [(cls, attr) for w, cls, attr in stateful] == [(cls, attr) for cls, attr, _ in snap.wrapper_state]:
        for (w, _cls, attr), (_c, _a, value) in zip(stateful, snap.wrapper_state):
            setattr(w, attr, value)
        return
    by_class = {}  # another wrapper stack (same model): match by wrapper class
    for cls, attr, value in snap.wrapper_state:
        by_class.setdefault(cls, []).append((attr, value))
    for w in layers:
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
