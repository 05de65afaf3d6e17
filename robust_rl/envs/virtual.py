"""Virtual rollouts for look-ahead attacks: exact copies of a batch of envs, stepped without touching them.

``EnvListSims(envs)`` works on in-process envs (a list, or a DummyVecEnv's ``envs``); forks of env
servers are stepped concurrently (send all, then wait for all). ``VecEnvSims(venv)`` works through SB3's
``env_method`` and so also reaches the envs inside SubprocVecEnv workers. Both expose::

    virtual_begin(rows)            fork the real envs of these rows (exact copies at this instant)
    virtual_step(rows, actions) -> (obs, rewards, terminated, truncated) of the copies
    virtual_end(rows)              drop the copies
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from robust_rl.envs.snapshot import exact_layer, fork


def _stack(results):
    obs = np.stack([np.asarray(r[0]) for r in results])
    rewards = np.array([r[1] for r in results], dtype=np.float64)
    terminated = np.array([r[2] for r in results], dtype=bool)
    truncated = np.array([r[3] for r in results], dtype=bool)
    return obs, rewards, terminated, truncated


class EnvListSims:
    def __init__(self, envs: Sequence):
        self.envs = [exact_layer(e) for e in envs]
        self._copies: dict[int, object] = {}

    def virtual_begin(self, rows: np.ndarray) -> None:
        for r in rows:
            self._copies[int(r)] = fork(self.envs[int(r)])

    def virtual_step(self, rows: np.ndarray, actions: np.ndarray):
        copies = [self._copies[int(r)] for r in rows]
        if all(hasattr(c, "step_async") for c in copies):
            for c, a in zip(copies, actions):
                c.step_async(a)
            return _stack([c.step_wait() for c in copies])
        return _stack([c.step(a) for c, a in zip(copies, actions)])

    def nominal_rollouts(self, rows: np.ndarray, steps, spec):
        """Nominal rollouts inside the rows' env servers, one request each (``rollout.nominal_rollouts``);
        None when these envs do not run in servers."""
        from robust_rl.envs.rollout import nominal_rollouts

        return nominal_rollouts(self.envs, rows, steps, spec)

    def virtual_end(self, rows: np.ndarray) -> None:
        for r in rows:
            copy = self._copies.pop(int(r), None)
            if copy is not None:
                copy.close()


class VecEnvSims:
    """Through ``VecEnv.env_method`` (SubprocVecEnv included); the exact layer's ``rr_virtual_*`` methods
    run where the env lives."""

    def __init__(self, venv):
        self.venv = venv

    def virtual_begin(self, rows: np.ndarray) -> None:
        self.venv.env_method("rr_virtual_begin", indices=[int(r) for r in rows])

    def virtual_step(self, rows: np.ndarray, actions: np.ndarray):
        return _stack([self.venv.env_method("rr_virtual_step", a, indices=[int(r)])[0]
                       for r, a in zip(rows, actions)])

    def virtual_end(self, rows: np.ndarray) -> None:
        self.venv.env_method("rr_virtual_end", indices=[int(r) for r in rows])


def sims_for(envs_or_venv) -> EnvListSims | VecEnvSims:
    """The right simulator handle for a list of envs, a DummyVecEnv or any other SB3 VecEnv."""
    if isinstance(envs_or_venv, (list, tuple)):
        return EnvListSims(envs_or_venv)
    inner = envs_or_venv
    while hasattr(inner, "venv"):
        inner = inner.venv
    if hasattr(inner, "envs"):
        return EnvListSims(inner.envs)
    return VecEnvSims(inner)


class VirtualRolloutMixin:
    """``rr_virtual_*`` on an exact layer: keep one forked copy while a look-ahead runs."""

    _virtual = None

    def rr_virtual_begin(self) -> None:
        if self._virtual is not None:
            self._virtual.close()
        self._virtual = self.rr_fork()

    def rr_virtual_step(self, action):
        if self._virtual is None:
            raise ValueError("rr_virtual_step before rr_virtual_begin")
        return self._virtual.step(action)

    def rr_virtual_end(self) -> None:
        if self._virtual is not None:
            self._virtual.close()
            self._virtual = None
