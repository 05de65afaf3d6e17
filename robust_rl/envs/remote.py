"""``RemoteEnv``: a gymnasium env whose simulator lives in a forkable env server (see ``_server``).

Snapshots are forked copies of the server: ``capture`` forks a paused copy, ``restore`` forks that copy
again and points the env at the new process, ``fork`` gives an independent exact copy. Each costs one
``os.fork`` of a small torch-free process, independent of the episode's length.
"""

from __future__ import annotations

import atexit
import os
import socket
import subprocess
import sys
import threading
import weakref
from typing import Any

import gymnasium as gym
import numpy as np

from robust_rl.envs._server import recv_fd, recv_msg, send_msg
from robust_rl.envs.virtual import VirtualRolloutMixin


class EnvServerError(RuntimeError):
    """The env server failed (the remote traceback is attached)."""


class _Zygote:
    """One per main process: spawns env servers by forking a pre-imported Python."""

    _lock = threading.Lock()
    _instance: _Zygote | None = None

    def __init__(self):
        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "robust_rl.envs._server", str(theirs.fileno())],
            pass_fds=(theirs.fileno(),), env=env, stdin=subprocess.DEVNULL,
        )
        theirs.close()
        self.sock = ours
        self.pid = os.getpid()

    @classmethod
    def get(cls) -> _Zygote:
        with cls._lock:
            inst = cls._instance
            if inst is None or inst.pid != os.getpid() or inst.proc.poll() is not None:
                inst = cls._instance = _Zygote()
            return inst

    def make(self, env_id: str, kwargs: dict[str, Any]) -> socket.socket:
        with self._lock:
            send_msg(self.sock, ("make", env_id, kwargs))
            fd = _recv_fd_or_error(self.sock)
            reply = recv_msg(self.sock)
        if reply[0] != "ok":
            os.close(fd)
            raise EnvServerError(reply[1])
        return socket.socket(fileno=fd)

    def close(self):
        try:
            self.sock.close()
            self.proc.wait(timeout=5)
        except Exception:
            self.proc.kill()


def _recv_fd_or_error(sock: socket.socket) -> int:
    # On failure the server sends an error message instead of a descriptor; the two are told apart by
    # peeking at the first byte: descriptors arrive with the payload b"F", messages start with a length.
    head = sock.recv(1, socket.MSG_PEEK)
    if head == b"F":
        return recv_fd(sock)
    reply = recv_msg(sock)
    raise EnvServerError(reply[1] if len(reply) > 1 else str(reply))


@atexit.register
def _close_zygote():  # pragma: no cover - interpreter shutdown
    if _Zygote._instance is not None and _Zygote._instance.pid == os.getpid():
        _Zygote._instance.close()


def _fork_over(sock: socket.socket) -> socket.socket:
    """Ask the server on ``sock`` to fork; return the socket of the new exact copy."""
    send_msg(sock, ("fork",))
    fd = _recv_fd_or_error(sock)
    recv_msg(sock)
    return socket.socket(fileno=fd)


def _close_sock(sock: socket.socket) -> None:
    try:
        send_msg(sock, ("close",))
    except OSError:
        pass
    sock.close()


class RemoteSnapshot:
    """A paused, exact copy of a ``RemoteEnv`` at one instant. Restoring it forks it again."""

    def __init__(self, env_id: str, sock: socket.socket, elapsed: int):
        self.env_id = env_id
        self._sock = sock
        self.elapsed_steps = elapsed
        self._finalizer = weakref.finalize(self, _close_sock, sock)

    def _fork(self) -> socket.socket:
        return _fork_over(self._sock)

    def close(self) -> None:
        self._finalizer()


class RemoteEnv(VirtualRolloutMixin, gym.Env):
    """Gymnasium env proxied to an env server. Behaves like ``gym.make(env_id, **kwargs)``."""

    exact_method = "fork"

    def __init__(self, env_id: str, _sock: socket.socket | None = None, **kwargs):
        self.env_id = env_id
        self._kwargs = kwargs
        self._sock = _sock if _sock is not None else _Zygote.get().make(env_id, kwargs)
        self._finalizer = weakref.finalize(self, _close_sock, self._sock)
        self._pending = False
        self._virtual: RemoteEnv | None = None
        self.elapsed_steps = 0
        meta = self._call("attr", "observation_space", (), {}, False), self._call("attr", "action_space", (), {},
                                                                                 False)
        self.observation_space, self.action_space = meta
        self.spec = gym.spec(env_id)
        self.metadata = self._call("attr", "metadata", (), {}, False)
        self.render_mode = kwargs.get("render_mode")

    # -- transport ------------------------------------------------------------------------------------
    def _call(self, *msg):
        send_msg(self._sock, msg)
        return self._reply()

    def _reply(self):
        reply = recv_msg(self._sock)
        if reply[0] != "ok":
            raise EnvServerError(f"{self.env_id}: {reply[1]}" + (f"\n{reply[2]}" if len(reply) > 2 else ""))
        return reply[1]

    # -- gymnasium API --------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self.elapsed_steps = 0
        return self._call("reset", seed, options)

    def step(self, action):
        self.step_async(action)
        return self.step_wait()

    def step_async(self, action) -> None:
        """Send a step without waiting (step several servers concurrently, then ``step_wait`` each)."""
        send_msg(self._sock, ("step", np.asarray(action)))
        self._pending = True

    def step_wait(self):
        self._pending = False
        self.elapsed_steps += 1
        return self._reply()

    def get_attr(self, name: str):
        return self._call("attr", name, (), {}, False)

    def call(self, name: str, *args, **kwargs):
        return self._call("attr", name, args, kwargs, True)

    def render(self):
        return self.call("render")

    def close(self) -> None:
        if self._virtual is not None:
            self._virtual.close()
            self._virtual = None
        self._finalizer()

    # -- rollouts inside the server ----------------------------------------------------------------------
    def rr_rollout_async(self, deltas, spec: dict, gamma: float = 1.0, record: bool = False,
                         cast: bool = True) -> None:
        """Start K closed-loop rollouts from the current state inside the server (one forked copy each, the
        victim's numpy ``spec`` choosing the nominal actions there): one request, however many virtual steps.
        ``deltas`` (K, L, d). ``cast``: step with actions in the action space's dtype (as ``evaluate`` steps the
        real env) rather than float64. Collect with ``rr_rollout_wait``; send to several servers first."""
        send_msg(self._sock, ("rollout", spec, np.asarray(deltas, dtype=np.float64), float(gamma), bool(record),
                              bool(cast)))

    def rr_can_rollout(self) -> bool:
        return True

    def rr_rollout_wait(self) -> list:
        """Per candidate: (discounted return, alive, last obs, steps, states, nominal actions) — the last two
        filled only with ``record=True`` (the observation after each step and the nominal action before it)."""
        return self._reply()

    # -- exact copies -----------------------------------------------------------------------------------
    def _fork_sock(self) -> socket.socket:
        return _fork_over(self._sock)

    def rr_capture(self) -> RemoteSnapshot:
        return RemoteSnapshot(self.env_id, self._fork_sock(), self.elapsed_steps)

    def rr_restore(self, snapshot: RemoteSnapshot) -> None:
        if not isinstance(snapshot, RemoteSnapshot) or snapshot.env_id != self.env_id:
            raise ValueError(f"cannot restore a snapshot of {getattr(snapshot, 'env_id', snapshot)!r} into "
                             f"{self.env_id!r}; capture it from an env of the same id")
        new = snapshot._fork()
        self._finalizer()
        self._sock = new
        self._finalizer = weakref.finalize(self, _close_sock, new)
        self.elapsed_steps = snapshot.elapsed_steps

    def rr_fork(self) -> RemoteEnv:
        clone = RemoteEnv.__new__(RemoteEnv)
        clone.__dict__.update({k: v for k, v in self.__dict__.items() if k not in ("_sock", "_finalizer")})
        clone._sock = self._fork_sock()
        clone._finalizer = weakref.finalize(clone, _close_sock, clone._sock)
        clone._virtual = None
        clone._pending = False
        return clone

    def __repr__(self) -> str:
        return f"RemoteEnv<{self.env_id}>"
