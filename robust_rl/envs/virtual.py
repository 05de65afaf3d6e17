"""Virtual rollouts for look-ahead attacks: exact copies of a batch of envs, stepped without touching them.

``EnvListSims(envs)`` works on in-process envs (a list, or a DummyVecEnv's ``envs``); forks of env
servers are stepped concurrently (send all, then wait for all). ``VecEnvSims(venv)`` works through SB3's
``env_method`` and so also reaches the envs inside SubprocVecEnv workers. Both expose::

    virtual_begin(rows)            fork the real envs of these rows (exact copies at this instant)
    virtual_step(rows, actions) -> (obs, rewards, terminated, truncated) of the copies
    virtual_end(rows)              drop the copies

``EnvListSims`` also gives LAS its nominal look-ahead from the env servers where the rows' episodes live
(``nominal_rollouts``, ``arm_lookahead``); for a single hybrid env, where it runs is a rule on the episode's
step count (``SINGLE_SERVED_FROM``), and both places give the same numbers.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from robust_rl.envs.rollout import nominal_rollouts, runs_in_server
from robust_rl.envs.snapshot import exact_layer, fork


def _stack(results):
    obs = np.stack([np.asarray(r[0]) for r in results])
    rewards = np.array([r[1] for r in results], dtype=np.float64)
    terminated = np.array([r[2] for r in results], dtype=bool)
    truncated = np.array([r[3] for r in results], dtype=bool)
    return obs, rewards, terminated, truncated


SERVED_LOOKAHEAD = True
"""LAS's look-ahead brought by the real step from spare copies in the env servers (False: as before, a request
per look-ahead once the episode lives in a server, in-process replay before; benchmarks compare the two)."""
SINGLE_SERVED_FROM: int | None = None
"""The episode step from which a single hybrid env's look-ahead comes from its mirror server while the episode
itself is still in-process (before, replay forks in-process: they cost O(t), a server's look-ahead costs about
the same at every t). None: from the env's own ``switch_at``, where its snapshots become forks anyway. A rule on
the step count alone, so the path is the same on every machine and run; either path gives the same numbers
(``tests/test_las_lookahead.py`` runs LAS both ways)."""


class EnvListSims:
    def __init__(self, envs: Sequence):
        self.envs = [exact_layer(e) for e in envs]
        self._copies: dict[int, object] = {}

    def _serve_single(self, layer, ahead: int = 0) -> bool:
        """Whether the single env's look-ahead (``ahead`` steps from now) runs in its server: always for an env
        that lives in one; for a hybrid env once it has a mirror or a server (kept for the episode), or from step
        ``SINGLE_SERVED_FROM`` (default: its ``switch_at``) on. One env's look-ahead is a one-row forward pass on
        either path, so the choice changes the cost, never a number."""
        t = int(getattr(layer, "elapsed_steps", 0)) + ahead
        if not hasattr(layer, "_shadow"):  # not a hybrid env: it lives in its server
            return layer.rr_can_rollout()
        start = layer.switch_at if SINGLE_SERVED_FROM is None else SINGLE_SERVED_FROM
        return layer._shadow is not None or layer._remote is not None or t >= start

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

    def nominal_rollouts(self, rows: np.ndarray, steps, spec, token: str | None = None):
        """LAS's nominal look-ahead inside the rows' env servers: per row (states, nominal actions, ended), or
        None where the look-ahead is to run on forked copies from the main process.

        Which path a look-ahead takes never changes a number where it matters: the servers' nominal actions are
        the victim's one-row forward pass, and a batched forward pass can differ from it in the last bits. So a
        batch of rows runs in the servers exactly where it did before (every row's episode in a server for its
        own reasons, ``rollout.nominal_rollouts``); the row of a single env (one-row passes either way) always
        does. With
        ``token`` (LAS's name for ``spec``), a row armed by ``arm_lookahead`` takes the look-ahead its last step
        brought; the others send one request each."""
        layers = [exact_layer(self.envs[int(r)]) for r in rows]
        fast = SERVED_LOOKAHEAD and token is not None and all(hasattr(layer, "rr_take_lookahead") for layer in layers)
        single = len(self.envs) == 1
        served = fast and ((single and self._serve_single(layers[0])) or all(map(runs_in_server, layers)))
        if not served:
            return None if single and fast else nominal_rollouts(self.envs, rows, steps, spec)
        out = [layer.rr_take_lookahead(s, token) for layer, s in zip(layers, steps)]
        asked = [i for i, o in enumerate(out) if o is None]
        for i in asked:  # float64 actions, as LAS steps forked copies (``virtual_step``): the same numbers
            zeros = np.zeros((1, int(steps[i]), layers[i].action_space.shape[0]))
            layers[i].rr_rollout_async(zeros, spec, 1.0, True, False, early=True)
        for i in asked:
            _ret, alive, _obs, _n, states, actions = layers[i].rr_rollout_wait()[0]
            out[i] = (states, actions, not alive)
        return out

    def arm_lookahead(self, rows: np.ndarray, steps: np.ndarray, spec, token: str, then=None) -> None:
        """Have the next real step of each row bring LAS's next look-ahead (``steps`` nominal steps from the
        state it reaches; ``RemoteEnv.rr_arm``): one request per real step instead of two. ``then``: per row,
        whether the step after that wants a look-ahead too (default: yes). Rows that the next
        ``nominal_rollouts`` would serve from the main process are left alone."""
        layers = [exact_layer(self.envs[int(r)]) for r in rows]
        if not SERVED_LOOKAHEAD or not all(hasattr(layer, "rr_arm") for layer in layers):
            return
        single = len(self.envs) == 1  # one row: its look-ahead runs where ``_serve_single`` says
        if single and not self._serve_single(layers[0], ahead=1):
            return
        if not single and not all(layer.rr_can_rollout() for layer in layers):
            return
        then = np.ones(len(layers), dtype=bool) if then is None else then
        for layer, s, more in zip(layers, steps, then):
            if s >= 1:
                layer.rr_arm(int(s), token, spec, prefork=bool(more), move=single)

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
