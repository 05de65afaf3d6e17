"""Shared base of the in-process exact layers (MuJoCo state, replay): restore checks and a pool of spares.

``rr_fork`` restores this env's snapshot into a spare simulator of the same id, kept in a pool: closing a
fork hands its simulator back, so a look-ahead at every step does not rebuild an env each time.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from robust_rl.envs.snapshot import VirtualRolloutMixin


class InProcessExactEnv(VirtualRolloutMixin, gym.Wrapper):
    """Subclasses set ``exact_method`` and ``snapshot_type`` and implement ``rr_capture`` and ``_restore``."""

    exact_method = "in-process"
    snapshot_type: type = object

    def __init__(self, env: gym.Env, env_id: str, kwargs: dict[str, Any]):
        super().__init__(env)
        self.env_id = env_id
        self._kwargs = kwargs
        self._spares: list[InProcessExactEnv] = []
        self._virtual = None
        self._pool: list | None = None  # set on forks: where close() hands the simulator back

    def rr_capture(self):  # pragma: no cover - abstract
        raise NotImplementedError

    def _restore(self, snapshot) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _prepare_spare(self) -> None:
        """Called once on a freshly built spare, before its first restore."""

    def rr_restore(self, snapshot) -> None:
        if not isinstance(snapshot, self.snapshot_type) or snapshot.env_id != self.env_id:
            raise ValueError(f"cannot restore a snapshot of {getattr(snapshot, 'env_id', snapshot)!r} into "
                             f"{self.env_id!r}; capture it from an env of the same id")
        self._restore(snapshot)

    def rr_fork(self) -> InProcessExactEnv:
        """An independent exact copy; ``close()`` hands it back to this env's pool of spare simulators."""
        spare = self._spares.pop() if self._spares else None
        if spare is None:
            spare = type(self)(gym.make(self.env_id, **self._kwargs), self.env_id, self._kwargs)
            spare._prepare_spare()
            spare._pool = self._spares
        spare.rr_restore(self.rr_capture())
        return spare

    def close(self) -> None:
        if self._pool is not None:  # a fork: keep the simulator for the next fork
            self._pool.append(self)
            return
        for spare in self._spares:
            spare._pool = None
            spare.close()
        self._spares = []
        super().close()
