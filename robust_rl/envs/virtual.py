"""Virtual rollouts for look-ahead attacks: exact copies of a batch of envs, stepped without touching them.

``EnvListSims(envs)`` works on in-process envs (a list, or a DummyVecEnv's ``envs``); forks of env
servers are stepped concurrently (send all, then wait for all). ``VecEnvSims(venv)`` works through SB3's
``env_method`` and so also reaches the envs inside SubprocVecEnv workers. Both expose::

    virtual_begin(rows)            fork the real envs of these rows (exact copies at this instant)
    virtual_step(rows, actions) -> (obs, rewards, terminated, truncated) of the copies
    virtual_end(rows)              drop the copies
"""

from __future__ import annotations

import statistics
import time
from collections import deque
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
REPLAY_OFFSET = 5
"""A replay fork costs about (t + REPLAY_OFFSET) env steps (the reset included)."""
MIN_SAMPLES = 3
"""Timings of a path before its median is trusted."""
SERVED_GUESS = 1.5e-3
"""Seconds a real step is guessed to cost more with the look-ahead from the env server, before it is timed."""


class _PathCosts:
    """Wall-clock seconds per real step of a single env's two look-ahead paths: ``base + replay · (t +
    REPLAY_OFFSET)`` in-process (``replay``: per replayed step of a replay fork) and ``served`` from its server,
    each the median of its last ``SAMPLES`` timings. Timed from one look-ahead to the next, everything included:
    on a loaded machine the server's hand-offs and forks cost more than their own time, and this sees it."""

    SAMPLES = 16

    def __init__(self):
        self.samples = {name: deque(maxlen=self.SAMPLES) for name in ("replay", "base", "served")}
        self._mark: list | None = None  # [time, steps, path of this look-ahead, replay seconds since]

    def __getattr__(self, name):  # replay, base, served: the medians (None before MIN_SAMPLES timings)
        samples = self.__dict__.get("samples", {}).get(name)
        if samples is None:
            raise AttributeError(name)
        return statistics.median(samples) if len(samples) >= MIN_SAMPLES else None

    def tick(self, steps: int, path: str | None) -> None:
        """A look-ahead at episode step ``steps`` takes ``path`` ('served', 'replay' or None: not timed)."""
        now = time.perf_counter()
        if self._mark is not None and steps > self._mark[1]:
            then, before, last, replayed = self._mark
            n = steps - before
            if last == "served":
                self.samples["served"].append((now - then) / n)
            elif last == "replay":
                self.samples["base"].append((now - then - replayed) / n)
        self._mark = [now, steps, path, 0.0]

    def untimed(self) -> None:
        if self._mark is not None:
            self._mark[2] = None

    def replayed(self, seconds: float, steps: int) -> None:
        self.samples["replay"].append(seconds / (steps + REPLAY_OFFSET))
        if self._mark is not None:
            self._mark[3] += seconds

    def serve(self, steps: int) -> bool:
        replay, base, served = self.replay, self.base, self.served
        if replay is None or base is None:
            return False
        served = base + SERVED_GUESS if served is None else served
        return served <= base + replay * (steps + REPLAY_OFFSET)


_COSTS: dict = {}


class EnvListSims:
    def __init__(self, envs: Sequence):
        self.envs = [exact_layer(e) for e in envs]
        self._copies: dict[int, object] = {}
        # One env: its look-ahead may run in-process (replay forks, O(t)) or in its env server (O(1) but a few
        # process hand-offs, slow on a loaded machine): the numbers are the same, so the cheaper one is taken,
        # from timings kept per env id for the whole process (they describe the machine, not one evaluation).
        env_id = getattr(self.envs[0], "env_id", None) if len(self.envs) == 1 else None
        self._costs = _COSTS.setdefault(env_id, _PathCosts())

    def _serve_single(self, layer, ahead: int = 0) -> bool:
        """Whether the single env's look-ahead (``ahead`` steps from now) runs in its server."""
        t = int(getattr(layer, "elapsed_steps", 0)) + ahead
        if not hasattr(layer, "_shadow"):  # not a hybrid env: it lives in its server
            return layer.rr_can_rollout()
        if layer._shadow is not None or layer._remote is not None or t >= layer.switch_at:
            return True  # (a mirror made is kept for the episode)
        return self._costs.serve(t)

    def virtual_begin(self, rows: np.ndarray) -> None:
        timed = len(self.envs) == 1 and getattr(self.envs[0], "where", None) == "local"
        t0 = time.perf_counter()
        for r in rows:
            self._copies[int(r)] = fork(self.envs[int(r)])
        if timed:
            self._costs.replayed(time.perf_counter() - t0, self.envs[0].elapsed_steps)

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
            if single and fast:
                self._costs.tick(layers[0].elapsed_steps, "replay")
                return None
            return nominal_rollouts(self.envs, rows, steps, spec)
        if single:
            self._costs.tick(layers[0].elapsed_steps, "served")
        out = [layer.rr_take_lookahead(s, token) for layer, s in zip(layers, steps)]
        asked = [i for i, o in enumerate(out) if o is None]
        for i in asked:  # float64 actions, as LAS steps forked copies (``virtual_step``): the same numbers
            zeros = np.zeros((1, int(steps[i]), layers[i].action_space.shape[0]))
            layers[i].rr_rollout_async(zeros, spec, 1.0, True, False, early=True)
        for i in asked:
            _ret, alive, _obs, _n, states, actions = layers[i].rr_rollout_wait()[0]
            out[i] = (states, actions, not alive)
        if single and asked:  # timed where it came with the step (a request, the first of an episode, is not)
            self._costs.untimed()
        return out

    def arm_lookahead(self, rows: np.ndarray, steps: np.ndarray, spec, token: str, then=None) -> None:
        """Have the next real step of each row bring LAS's next look-ahead (``steps`` nominal steps from the
        state it reaches; ``RemoteEnv.rr_arm``): one request per real step instead of two. ``then``: per row,
        whether the step after that wants a look-ahead too (default: yes). Rows that the next
        ``nominal_rollouts`` would serve from the main process are left alone."""
        layers = [exact_layer(self.envs[int(r)]) for r in rows]
        if not SERVED_LOOKAHEAD or not all(hasattr(layer, "rr_arm") for layer in layers):
            return
        single = len(self.envs) == 1  # one row: its look-ahead runs where it is cheaper, whatever its age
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
