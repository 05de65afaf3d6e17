"""Public snapshot API: ``capture(env)``, ``restore(env, snapshot)``, ``fork(env)``; the exact layers' mixin.

All three are exact: after ``restore``, the same actions give bit-identical observations, rewards and
termination flags. They work on any env built by ``make_env`` (also under SB3's Monitor or other
wrappers: the exact layer is found by walking ``.env``). Envs without an exact method raise, naming
the fix, rather than returning an approximate copy.

Every exact layer also inherits ``VirtualRolloutMixin``: its ``rr_virtual_*`` methods step one forked copy
while a look-ahead runs (``virtual.VecEnvSims`` calls them where the env lives).
"""

from __future__ import annotations

import gymnasium as gym

from robust_rl.errors import UserError


def exact_layer(env):
    """The layer of ``env`` that implements exact snapshots, or raise ValueError."""
    layer = env
    seen = 0
    while layer is not None and seen < 64:
        if hasattr(type(layer), "rr_capture"):
            return layer
        layer = getattr(layer, "env", None)
        seen += 1
    name = getattr(getattr(env, "spec", None), "id", None) or type(env).__name__
    raise UserError(
        f"env {name!r} has no exact snapshot method (deepcopy of MuJoCo envs diverges, Box2D refuses it); "
        f"create it with robust_rl.envs.make_env({name!r})"
    )


def capture(env: gym.Env):
    """An exact snapshot of ``env``'s current state (simulator, wrappers, RNG)."""
    return exact_layer(env).rr_capture()


def restore(env: gym.Env, snapshot) -> None:
    """Put ``env`` (same env id as the snapshot's) exactly into the snapshot's state."""
    exact_layer(env).rr_restore(snapshot)


def fork(env: gym.Env) -> gym.Env:
    """An independent exact copy of ``env`` at this instant. Close it when done."""
    return exact_layer(env).rr_fork()


def snapshot_method(env: gym.Env) -> str:
    """'mujoco', 'fork' or 'replay': how this env's snapshots are made (and what they cost)."""
    return exact_layer(env).exact_method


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
