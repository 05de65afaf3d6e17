"""LAS's nominal look-ahead inside an env server, one request per real step, with the fork off the critical path.

A look-ahead needs an exact copy of the env at the state a real step reaches, and the only exact copy of a
Box2D world is a forked process. Forking is slow where it counts: about 1 ms for the server process here, and
a process that has just been forked waits for its first time slice (several ms on a loaded machine), while
waking one that already sleeps costs tens of µs. So the server keeps *spares*: copies of itself forked after an
earlier step, already asleep on a pipe. A ``steplook``/``shadow`` request (the executed action, the look-ahead
length, the policy spec) goes to the newest spare that is ready. The spare steps the actions it missed since
it was forked (exact: the same actions on an exact copy give the same states), runs the look-ahead with the
numpy policy and replies on the caller's socket, then exits. The server meanwhile steps its own env and forks
the next spare, while the caller is busy with its own work.

Replies: ``steplook`` (the env lives here) -> (obs, reward, terminated, truncated, info, look-ahead or None);
``shadow`` (this env mirrors one the caller steps in-process) -> look-ahead or None. A look-ahead is (states,
nominal actions, ended at the last state), the same numbers as a ``rollout`` request with zero δ's,
``record=True`` and ``cast=False``. This module must never import torch.
"""

from __future__ import annotations

import os
import pickle
import select
import traceback

from robust_rl.envs._numpy_loop import closed_loop_rollout
from robust_rl.envs._wire import send_msg

MAX_SPARES = 3
"""Spares kept at once (the newest ones; on a loaded machine the newest may not have run yet)."""


def nominal_lookahead(env, obs, spec, steps: int):
    import numpy as np

    zeros = np.zeros((int(steps), env.action_space.shape[0]))
    _ret, alive, _obs, _n, states, actions = closed_loop_rollout(env, obs, spec, zeros, 1.0, True, False)
    return states, actions, not alive


def _answer(kind, step, env, spec, steps):
    """The reply to a request whose step ``step`` (obs, reward, terminated, truncated, info) this copy took."""
    ended = step[2] or step[3]
    look = None if ended or steps <= 0 else nominal_lookahead(env, step[0], spec, steps)
    return ("ok", (*step, look) if kind == "steplook" else look)


def _run_copy(sock, job_or_fd, env, kind=None, step=None, spec=None, steps=0):
    """In a forked copy: (a spare) wait for its job, step the actions it missed, then (both) reply; never
    returns."""
    try:
        if step is None:
            with os.fdopen(job_or_fd, "rb") as fh:
                try:
                    kind, actions, steps, spec = pickle.load(fh)
                except EOFError:  # let go of: a newer copy served, or the server moved on
                    os._exit(0)
            for action in actions:
                obs, reward, terminated, truncated, info = env.step(action)
            step = (obs, float(reward), bool(terminated), bool(truncated), info)
        out = _answer(kind, step, env, spec, steps)
    except Exception as exc:  # pragma: no cover - reported to the caller
        out = ("err", f"{type(exc).__name__}: {exc}", traceback.format_exc())
    try:
        send_msg(sock, out)
    finally:
        os._exit(0)


class Spares:
    """The spares of one server process: [forked at step, job pipe (write end), ready pipe (read end), ready]."""

    def __init__(self):
        self.items: list[list] = []
        self.steps = 0  # steps of the env since its reset (or replay)
        self.log: list = []  # the actions from step ``base`` on: what the spares missed
        self.base = 0

    def clear(self, steps: int = 0) -> None:
        """Let every spare go (reset, replay, or this process is a snapshot copy whose spares are not its own:
        closing these ends does not end them; their server still holds its own)."""
        for item in self.items:
            os.close(item[1])
            os.close(item[2])
        self.items, self.log, self.steps, self.base = [], [], int(steps), int(steps)

    def _drop(self, item) -> None:
        os.close(item[1])
        os.close(item[2])
        self.items.remove(item)

    def fork(self, sock, env) -> None:
        """A spare at the env's current state, asleep until it gets a job."""
        job_r, job_w = os.pipe()
        ready_r, ready_w = os.pipe()
        if os.fork() == 0:
            try:  # whatever happens, this copy never returns into the server's loop
                os.close(job_w)
                os.close(ready_r)
                for item in self.items:  # only the server may hold the other spares' pipes (EOF lets them go)
                    os.close(item[1])
                    os.close(item[2])
                try:
                    os.write(ready_w, b"r")
                except OSError:  # the server stopped watching: it chose this spare (or let it go: EOF below)
                    pass
                os.close(ready_w)
                _run_copy(sock, job_r, env)
            finally:
                os._exit(0)
        os.close(job_r)
        os.close(ready_w)
        self.items.append([self.steps, job_w, ready_r, False])
        while len(self.items) > MAX_SPARES:
            self._drop(self.items[0])
        self._trim()

    def _take(self):
        """The newest spare that has run (else the newest); older ones are let go."""
        waiting = [item for item in self.items if not item[3]]
        if waiting:
            ready, _, _ = select.select([item[2] for item in waiting], [], [], 0)
            for item in waiting:
                item[3] = item[2] in ready
        chosen = next((item for item in reversed(self.items) if item[3]), self.items[-1])
        for item in list(self.items):
            if item is chosen:
                break
            self._drop(item)
        self.items.remove(chosen)
        os.close(chosen[2])
        return chosen

    def _trim(self) -> None:
        first = min((item[0] for item in self.items), default=self.steps)
        del self.log[:first - self.base]
        self.base = first

    def step_and_look(self, sock, env, specs: dict, msg):
        """Handle ``steplook``/``shadow`` (kind, action, steps, token, spec or None, fork a spare for the next
        request); returns the env's new observation."""
        kind, action, steps, token, spec, prefork = msg
        if spec is not None:
            specs[token] = spec
        spec = specs.get(token)
        self.log.append(action)
        job = None
        if steps > 0 and self.items:
            job = self._take()
            with os.fdopen(job[1], "wb") as fh:  # the spare catches up and replies while this one steps
                pickle.dump((kind, self.log[job[0] - self.base:], steps, spec), fh,
                            protocol=pickle.HIGHEST_PROTOCOL)
        obs, reward, terminated, truncated, info = env.step(action)
        self.steps += 1
        step = (obs, float(reward), bool(terminated), bool(truncated), info)
        ended = step[2] or step[3]
        if job is None:
            if steps > 0 and not ended and os.fork() == 0:  # no spare yet: a fresh copy looks ahead
                try:
                    _run_copy(sock, None, env, kind, step, spec, steps)
                finally:
                    os._exit(0)
            if steps <= 0 or ended:
                send_msg(sock, _answer(kind, step, env, spec, 0))
        if ended:
            self.clear(self.steps)
        elif prefork:
            self.fork(sock, env)
        else:
            self._trim()
        return obs
