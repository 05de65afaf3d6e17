"""``HybridExactEnv``: replay while the episode is young, an env server's forks once it is old.

Both methods are exact, and their costs cross over. A forked copy of an env server costs a few inter-process
round trips (about 3 ms here, more under load), whatever the step count. Replay costs t in-process env steps
(about 60 µs each for LunarLander), and its virtual steps need no IPC at all. For the short episodes an attack
makes on LunarLander, replay is the cheaper of the two (``benchmarks/las_cost.py``).

So the env runs in-process with a replay log. The first time a snapshot is needed at ``t >= switch_at``,
the episode moves into an env server: a fresh server replays the log once. From then on snapshots are
forks. The next ``reset`` brings the env back in-process. A reset without a seed first takes over the
server's RNG state, so the random stream continues exactly as if the env had never moved.

This is only for deterministic simulators (Box2D), where replay is exact. ``make_env(snapshot="auto")`` picks
it for Box2D envs, and any other non-MuJoCo env gets plain forks.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from robust_rl.envs.remote import RemoteEnv, RemoteSnapshot
from robust_rl.envs.replay import ReplayExactEnv, ReplaySnapshot
from robust_rl.envs.snapshot import VirtualRolloutMixin
from robust_rl.errors import UserError

HYBRID_SWITCH_AT = 100
"""Step count from which snapshots are forks. Replay to t = 100 costs about as much as two forks here."""


class HybridExactEnv(VirtualRolloutMixin, gym.Env):
    exact_method = "hybrid"

    def __init__(self, env_id: str, kwargs: dict[str, Any], switch_at: int | None = None):
        switch_at = HYBRID_SWITCH_AT if switch_at is None else switch_at
        if isinstance(switch_at, bool) or not isinstance(switch_at, int) or switch_at < 0:
            raise UserError(f"switch_at must be an integer >= 0, got {switch_at!r}")
        self.env_id = env_id
        self._kwargs = dict(kwargs)
        self.switch_at = switch_at
        self._local = ReplayExactEnv(gym.make(env_id, **kwargs), env_id, kwargs)
        self._remote: RemoteEnv | None = None
        self._shadow: RemoteEnv | None = None  # a server mirroring the in-process episode (LAS's look-ahead)
        self._rolling: RemoteEnv | None = None  # where the last ``rr_rollout_async`` went
        self._virtual = None
        self._pending: tuple | None = None
        self.observation_space = self._local.observation_space
        self.action_space = self._local.action_space
        self.spec = self._local.spec
        self.metadata = self._local.metadata
        self.render_mode = self._local.render_mode

    @property
    def elapsed_steps(self) -> int:
        return (self._remote or self._local).elapsed_steps

    @property
    def where(self) -> str:
        """'local' (in-process, replay snapshots) or 'server' (forked snapshots)."""
        return "local" if self._remote is None else "server"

    # -- gymnasium API --------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if self._remote is not None:
            if seed is None:  # continue the env's own random stream where the server left it
                state = self._remote.get_attr("unwrapped.np_random.bit_generator.state")
                self._local.env.unwrapped.np_random.bit_generator.state = state
            self._drop_remote()
        self._drop_shadow()
        return self._local.reset(seed=seed, options=options)

    def step(self, action):
        if self._remote is None and self._shadow is not None:
            self._shadow.rr_shadow_step(action)
        return (self._remote or self._local).step(action)

    def step_async(self, action) -> None:
        if self._remote is not None:
            self._remote.step_async(action)
            self._pending = None
        else:
            if self._shadow is not None:  # sent first: the mirror steps (and looks ahead) meanwhile
                self._shadow.rr_shadow_step(action)
            self._pending = (action,)

    def step_wait(self):
        if self._pending is not None:
            (action,), self._pending = self._pending, None
            return self._local.step(action)
        return self._remote.step_wait()

    def render(self):
        return (self._remote or self._local).render()

    def close(self) -> None:
        if self._virtual is not None:
            self._virtual.close()
            self._virtual = None
        self._drop_remote()
        self._drop_shadow()
        self._local.close()

    # -- exact copies -----------------------------------------------------------------------------------
    def _drop_remote(self) -> None:
        if self._remote is not None:
            self._remote.close()
            self._remote = None

    def _drop_shadow(self) -> None:
        if self._shadow is not None:
            self._shadow.close()
            self._shadow = None

    def _replayed(self) -> RemoteEnv:
        """A fresh env server holding the running episode (one replay of its log there)."""
        snap = self._local.rr_capture()
        remote = RemoteEnv(self.env_id, **self._kwargs)
        remote._call("replay", snap.reset_rng_state, snap.seed, snap.options, list(snap.actions))
        remote.elapsed_steps = snap.elapsed_steps
        return remote

    def _migrate(self) -> None:
        """Move the running episode into an env server: its mirror if it has one, else a replay there."""
        if self._shadow is not None:
            self._shadow._drain()
            self._remote, self._shadow = self._shadow, None
        else:
            self._remote = self._replayed()

    def _mirror(self) -> RemoteEnv:
        """The server that mirrors the in-process episode, made (one replay) on first use. Every later step is
        sent to it too (without waiting), so it stays an exact copy at the same instant."""
        if self._shadow is None:
            self._shadow = self._replayed()
        return self._shadow

    def _maybe_migrate(self) -> None:
        if self._remote is None and self._local.elapsed_steps >= self.switch_at:
            self._migrate()

    def rr_capture(self):
        self._maybe_migrate()
        return self._local.rr_capture() if self._remote is None else self._remote.rr_capture()

    def rr_restore(self, snapshot) -> None:
        if getattr(snapshot, "env_id", None) != self.env_id or not isinstance(
                snapshot, ReplaySnapshot | RemoteSnapshot):
            raise ValueError(f"cannot restore a snapshot of {getattr(snapshot, 'env_id', snapshot)!r} into "
                             f"{self.env_id!r}; capture it from an env of the same id")
        self._drop_shadow()  # the episode jumps: a mirror would be out of step
        if isinstance(snapshot, ReplaySnapshot):
            self._drop_remote()
            self._local.rr_restore(snapshot)
        else:
            if self._remote is None:
                self._remote = RemoteEnv(self.env_id, **self._kwargs)
            self._remote.rr_restore(snapshot)

    def rr_can_rollout(self) -> bool:
        """Whether rollouts run inside a server now: once the episode is (or is due to move) there. While it is
        young, forks are in-process replays, cheaper than a forked server (``HYBRID_SWITCH_AT``). A mirror
        (``rr_arm``) does not count: which path a batched look-ahead takes stays what it was."""
        return self._remote is not None or self.elapsed_steps >= self.switch_at

    def rr_rollout_async(self, deltas, spec: dict, gamma: float = 1.0, record: bool = False,
                         cast: bool = True, *, early: bool = False) -> None:
        """Rollouts inside the env server (see ``RemoteEnv.rr_rollout_async``); moves the episode there first,
        or with ``early=True`` runs them in its mirror (the episode stays in-process; ``rr_arm``)."""
        if self._remote is None and not early:
            self._migrate()
        self._rolling = self._remote or self._mirror()
        self._rolling.rr_rollout_async(deltas, spec, gamma, record, cast)

    def rr_rollout_wait(self) -> list:
        return self._rolling.rr_rollout_wait()

    def rr_arm(self, steps: int, token: str, spec: dict, *, prefork: bool = True, move: bool = False) -> bool:
        """Have the next step bring LAS's next look-ahead (``RemoteEnv.rr_arm``): from the env server where the
        episode lives there, else from its mirror (made now if needed) where the episode is due to move
        (``switch_at``) or with ``move=True``; the episode itself stays in-process. Returns whether armed."""
        target = self._remote or self._shadow
        if target is None:
            if not move and self.elapsed_steps + 1 < self.switch_at:
                return False
            target = self._mirror()
        target.rr_arm(steps, token, spec, prefork=prefork)
        return True

    def rr_take_lookahead(self, steps: int, token: str):
        target = self._remote or self._shadow
        return None if target is None else target.rr_take_lookahead(steps, token)

    def rr_fork(self):
        self._maybe_migrate()
        return self._local.rr_fork() if self._remote is None else self._remote.rr_fork()

    def __repr__(self) -> str:
        return f"HybridExactEnv<{self.env_id}, {self.where}, switch_at={self.switch_at}>"
