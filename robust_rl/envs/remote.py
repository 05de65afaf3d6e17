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

from robust_rl.envs._wire import recv_fd, recv_msg, send_msg
from robust_rl.envs.snapshot import VirtualRolloutMixin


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
        self.imported: list[str] = []  # --gym-packages this zygote has imported (robust_rl.envs.registry)

    @classmethod
    def get(cls) -> _Zygote:
        with cls._lock:
            inst = cls._instance
            if inst is None or inst.pid != os.getpid() or inst.proc.poll() is not None:
                inst = cls._instance = _Zygote()
            return inst

    def make(self, env_id: str, kwargs: dict[str, Any]) -> socket.socket:
        from robust_rl.envs.registry import GYM_PACKAGES

        with self._lock:
            wanted = [name for name in GYM_PACKAGES if name not in self.imported]
            if wanted:  # custom envs register on import: the zygote imports what this process did
                send_msg(self.sock, ("import", wanted, [p for p in sys.path if isinstance(p, str)]))
                reply = recv_msg(self.sock)
                if reply[0] != "ok":
                    raise EnvServerError(reply[1])
                self.imported.extend(wanted)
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


_PR_SET_CHILD_SUBREAPER = 36


def adopt_orphans() -> None:
    """Make this process a child subreaper (Linux; elsewhere nothing): env servers and forked copies whose parent
    exits first are reparented to it rather than to init, so ``env_server_cpu`` can still wait for them."""
    import ctypes

    try:
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_CHILD_SUBREAPER, 1, 0, 0, 0)
    except (OSError, AttributeError):  # not Linux: orphans leave the tree (their CPU is not counted)
        pass


def env_server_cpu() -> float:
    """CPU seconds (user + system) of the env servers this process started and of their forked copies, so far.

    Closes this process's zygote (it is started again on the next env server) and waits for it, and waits for
    every exited child, then reads ``RUSAGE_CHILDREN``: the servers reap their copies and the zygote its
    servers (``robust_rl.envs._server._reap``), so their CPU reaches this process through the zygote. Servers
    still open (an env not yet closed) count only once they exit; call it after closing the envs. Includes any
    other child this process has waited for."""
    import gc
    import resource

    from robust_rl.envs._children import reap_children

    gc.collect()  # closes env servers whose env objects are gone
    with _Zygote._lock:
        inst = _Zygote._instance
        if inst is not None and inst.pid == os.getpid():
            inst.close()
            _Zygote._instance = None
    reap_children()
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return float(ru.ru_utime + ru.ru_stime)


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
        self._armed: tuple | None = None  # (steps, token, spec): look ahead with the next step (``rr_arm``)
        self._looking: tuple | None = None  # (steps, token) of the step in flight
        self._lookahead: tuple | None = None  # (elapsed_steps, steps, token, result) of the last step
        self._specs_sent: set = set()  # spec tokens this server holds
        self._inbox: list = []  # replies owed for ``rr_shadow_step``s, oldest first: (elapsed, steps, token)
        self.elapsed_steps = 0
        meta = self._call("attr", "observation_space", (), {}, False), self._call("attr", "action_space", (), {},
                                                                                 False)
        self.observation_space, self.action_space = meta
        self.spec = gym.spec(env_id)
        self.metadata = self._call("attr", "metadata", (), {}, False)
        self.render_mode = kwargs.get("render_mode")

    # -- transport ------------------------------------------------------------------------------------
    def _call(self, *msg):
        self._drain()
        send_msg(self._sock, msg)
        return self._reply()

    def _drain(self) -> None:
        """Read the replies owed for shadow steps (in order); keep the look-ahead the last one brought."""
        while self._inbox:
            elapsed, steps, token = self._inbox.pop(0)
            look = self._reply()
            if look is not None and not self._inbox:
                self._lookahead = (elapsed, steps, token, look)

    def _reply(self):
        reply = recv_msg(self._sock)
        if reply[0] != "ok":
            raise EnvServerError(f"{self.env_id}: {reply[1]}" + (f"\n{reply[2]}" if len(reply) > 2 else ""))
        return reply[1]

    # -- gymnasium API --------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self.elapsed_steps = 0
        self._armed = self._lookahead = None
        return self._call("reset", seed, options)

    def step(self, action):
        self.step_async(action)
        return self.step_wait()

    def step_async(self, action) -> None:
        """Send a step without waiting (step several servers concurrently, then ``step_wait`` each). When armed
        (``rr_arm``), the same request also asks for the nominal look-ahead from the state the step reaches."""
        self._drain()
        armed, self._armed, self._lookahead = self._armed, None, None
        if armed is None:
            send_msg(self._sock, ("step", np.asarray(action)))
        else:
            steps, token, spec, prefork = armed
            send_msg(self._sock, ("steplook", np.asarray(action), steps, token,
                                  None if token in self._specs_sent else spec, prefork))
            self._specs_sent.add(token)
            self._looking = (steps, token)
        self._pending = True

    def step_wait(self):
        self._pending = False
        self.elapsed_steps += 1
        looking, self._looking = self._looking, None
        if looking is None:
            return self._reply()
        *step, look = self._reply()
        if look is not None:
            self._lookahead = (self.elapsed_steps, *looking, look)
        return tuple(step)

    # -- LAS's look-ahead, one request per real step ----------------------------------------------------------
    def rr_arm(self, steps: int, token: str, spec: dict, *, prefork: bool = True, move: bool = False) -> bool:
        """With the next ``step``, also run LAS's nominal look-ahead of ``steps`` steps (the victim's numpy
        ``spec``, sent once per server under ``token``) from the state that step reaches, in a copy of the
        server (``_lookahead``): the step's reply carries it. Collect it with ``rr_take_lookahead``.
        ``prefork``: the step after that wants a look-ahead too (the server forks a spare copy for it).
        (``move``: for ``HybridExactEnv``'s signature.) Returns True: armed."""
        self._armed = (int(steps), str(token), spec, bool(prefork))
        return True

    def rr_shadow_step(self, action) -> None:
        """Step this env as a mirror of one the caller steps itself (``HybridExactEnv``), without waiting: the
        reply (the armed look-ahead, or None) is read when needed (``rr_take_lookahead``, or before any other
        request)."""
        if any(owed[1] > 0 for owed in self._inbox):  # a copy is still to reply: keep the replies in order
            self._drain()
        armed, self._armed, self._lookahead = self._armed, None, None
        steps, token, spec, prefork = (0, None, None, False) if armed is None else armed
        send_msg(self._sock, ("shadow", np.asarray(action), steps, token,
                              None if token is None or token in self._specs_sent else spec, prefork))
        if token is not None:
            self._specs_sent.add(token)
        self.elapsed_steps += 1
        self._inbox.append((self.elapsed_steps, steps, token))

    def rr_take_lookahead(self, steps: int, token: str):
        """The look-ahead armed for the current state, (states, nominal actions, ended), or None (not armed,
        another length or spec, or the env moved since)."""
        self._drain()
        look, self._lookahead = self._lookahead, None
        if look is None or look[:3] != (self.elapsed_steps, int(steps), str(token)):
            return None
        return look[3]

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
                         cast: bool = True, *, early: bool = False) -> None:
        """Start K closed-loop rollouts from the current state inside the server (one forked copy each, the
        victim's numpy ``spec`` choosing the nominal actions there): one request, however many virtual steps.
        ``deltas`` (K, L, d). ``cast``: step with actions in the action space's dtype (as ``evaluate`` steps the
        real env) rather than float64. Collect with ``rr_rollout_wait``; send to several servers first.
        (``early``: for ``HybridExactEnv``'s signature; this env always lives in a server.)"""
        self._drain()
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
        self._drain()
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
        self._armed = self._lookahead = None
        self._inbox = []  # the old server's owed replies went with it
        self._specs_sent = set()  # the snapshot's server may predate some of them

    def rr_fork(self) -> RemoteEnv:
        clone = RemoteEnv.__new__(RemoteEnv)
        clone.__dict__.update({k: v for k, v in self.__dict__.items() if k not in ("_sock", "_finalizer")})
        clone._sock = self._fork_sock()
        clone._finalizer = weakref.finalize(clone, _close_sock, clone._sock)
        clone._virtual = None
        clone._pending = False
        clone._armed = clone._looking = clone._lookahead = None
        clone._inbox = []
        clone._specs_sent = set(self._specs_sent)  # a fork of this server holds the same specs
        return clone

    def __repr__(self) -> str:
        return f"RemoteEnv<{self.env_id}>"
