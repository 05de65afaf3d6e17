"""``run_limited``: run a function in a child process under resource limits (for evaluating submissions).

The child is forked from a ``forkserver`` (a clean interpreter that has imported this module, so torch and
SB3 are loaded once, not per child) and, before calling the function, sets

- ``RLIMIT_AS`` (address space, ``memory_mb``): an allocation past it raises MemoryError in the child;
- ``RLIMIT_CPU`` (``cpu_s``): at the soft limit the kernel sends SIGXCPU, which ends the child;
- ``RLIMIT_FSIZE`` (``fsize_mb``): a write past it fails with EFBIG (Python ignores SIGXFSZ), so no file the
  child writes grows beyond it;
- ``RLIMIT_CORE`` 0 (no core dumps) and ``prctl(PR_SET_NO_NEW_PRIVS)`` (no setuid/file-capability gains
  through exec);
- when it runs as root, it drops every capability (``capset``; ``drop_caps``), so it cannot raise its own hard
  limits back (CAP_SYS_RESOURCE) nor read others' files; as uid 0 it still owns root's files, and with
  no-new-privs an exec does not give the capabilities back.

The limits themselves are set by ``robust_rl.security.rlimits``, the parent-death signal by ``robust_rl.process``
(the names of both stay importable from here).

The child is a small supervisor: it leads its own process group, forks the worker that calls the function,
and waits. Nothing outlives the process that called ``run_limited``, even when that one is killed with
SIGKILL: the supervisor has a parent-death signal (``prctl(PR_SET_PDEATHSIG, SIGTERM)``; its parent is the
forkserver, which exits when the calling process does) and, on it or when it sees the calling process gone,
kills its whole process group (the worker and whatever the worker started); the worker has
``PR_SET_PDEATHSIG, SIGKILL`` towards the supervisor. Each checks, right after arming the signal, that its
parent is still the one it was forked from (the parent may have died before), and exits if not.

While it runs, the function may call :func:`report_progress` ``(done, total)``; when the parent passed
``progress=`` to ``run_limited``, each report crosses the same pipe as a small JSON message before the result
and the parent calls ``progress(done, total)`` with it (elsewhere a report does nothing).

The parent also enforces a wall-clock limit (``wall_s``; a sleeping child uses no CPU) and kills the child
when it passes. The result comes back as JSON over a pipe (``recv_bytes`` with a size cap), ndarrays as
``.npy`` bytes read with ``allow_pickle=False``: the parent never unpickles anything the child sends.
A child that exceeds a limit, crashes or raises gives a :class:`SandboxError` (a ValueError, so the CLI
prints its one line and exits 2). The function and its arguments go the other way, parent to child, by
pickle: pass a module-level function and plain arguments (paths, env ids, numbers).

Not covered: the number of processes/threads the child may start and its network access; run the whole
leaderboard in a container for those.
"""

from __future__ import annotations

import base64
import errno
import io
import json
import multiprocessing
import os
import resource
import signal
import time
from collections.abc import Callable
from multiprocessing.connection import wait

import numpy as np

from robust_rl.errors import UserError
from robust_rl.process import PR_SET_PDEATHSIG, set_parent_death_signal  # noqa: F401  (kept importable from here)
from robust_rl.security.rlimits import (  # noqa: F401  (public names of the sandbox, kept importable from it)
    BLAS_THREAD_VARS,
    PR_SET_NO_NEW_PRIVS,
    limit_this_process,
    set_blas_threads,
    set_limits,
)

_OWNER_POLL_S = 0.5  # how often the supervisor checks that the process that called run_limited is alive
_PROGRESS_CONN = None  # in a worker whose parent listens for progress: the pipe's sending end
_ND = "__ndarray__"


class SandboxError(UserError):
    """A sandboxed run that did not return a result. ``kind``: memory, cpu, fsize, wall, result, signal,
    error (the child raised; ``child_type`` names the exception)."""

    def __init__(self, message: str, kind: str, child_type: str | None = None):
        super().__init__(message)
        self.kind = kind
        self.child_type = child_type


class SandboxBug(RuntimeError):
    """The sandboxed child raised something other than a bad-input error: a bug, reported with its traceback."""


# -- results: JSON values and ndarrays only ------------------------------------------------------------
def encode_result(obj):
    """``obj`` as JSON-ready data; ndarrays (numeric) become ``{"__ndarray__": base64 .npy}``."""
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind not in "biufc":
            raise TypeError(f"an ndarray of dtype {obj.dtype} cannot leave the sandbox; return numeric arrays")
        buf = io.BytesIO()
        np.save(buf, obj, allow_pickle=False)
        return {_ND: base64.b64encode(buf.getvalue()).decode("ascii")}
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, (list, tuple)):
        return [encode_result(x) for x in obj]
    if isinstance(obj, dict):
        if not all(isinstance(k, str) and k != _ND for k in obj):
            raise TypeError(f"result dicts need str keys other than {_ND!r} to leave the sandbox")
        return {k: encode_result(v) for k, v in obj.items()}
    raise TypeError(f"a {type(obj).__name__} cannot leave the sandbox; return JSON values and ndarrays")


def decode_result(obj):
    if isinstance(obj, list):
        return [decode_result(x) for x in obj]
    if isinstance(obj, dict):
        if set(obj) == {_ND}:
            return np.load(io.BytesIO(base64.b64decode(obj[_ND])), allow_pickle=False)
        return {k: decode_result(v) for k, v in obj.items()}
    return obj


# -- the child -------------------------------------------------------------------------------------------
def _alive(pid: int) -> bool:
    """Whether ``pid`` is a live process (a zombie is dead)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return True


def _kill_own_group(*_args) -> None:
    """SIGKILL this process's group: the supervisor, its worker and everything the worker started."""
    try:
        os.killpg(0, signal.SIGKILL)
    finally:
        os._exit(1)


def _child(conn, fn, args, kwargs, limits) -> None:
    """The supervisor: lead a process group, fork the worker, wait for it; kill the group if the owner dies."""
    os.setpgid(0, 0)  # its own process group: the parent can stop it with everything it started
    owner = int(limits["owner_pid"])
    signal.signal(signal.SIGTERM, _kill_own_group)
    signal.signal(signal.SIGHUP, _kill_own_group)
    set_parent_death_signal(signal.SIGTERM)  # the forkserver exits with the owner: then so does this group
    if os.getppid() != limits.get("forkserver_pid", os.getppid()) or not _alive(owner):
        _kill_own_group()  # the owner died before the signal was armed
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
    if limits["quiet"]:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
    supervisor = os.getpid()
    pid = os.fork()
    if pid == 0:  # the worker
        try:
            for sig in (signal.SIGTERM, signal.SIGHUP, signal.SIGALRM):
                signal.signal(sig, signal.SIG_DFL)
            if set_parent_death_signal(signal.SIGKILL) and os.getppid() != supervisor:
                os._exit(1)
            _work(conn, fn, args, kwargs, limits)
        finally:
            os._exit(0)
    conn.close()  # the worker holds the only sending end: its death is the parent's EOF

    def check_owner(*_args) -> None:
        if not _alive(owner):
            _kill_own_group()

    signal.signal(signal.SIGALRM, check_owner)  # waitpid is interrupted, the check runs, waitpid resumes
    signal.setitimer(signal.ITIMER_REAL, _OWNER_POLL_S, _OWNER_POLL_S)
    _, status = os.waitpid(pid, 0)
    signal.setitimer(signal.ITIMER_REAL, 0)
    if os.WIFSIGNALED(status):  # die as the worker died, so the parent reports the limit that stopped it
        sig = os.WTERMSIG(status)
        if sig not in (signal.SIGKILL, signal.SIGSTOP):
            signal.signal(sig, signal.SIG_DFL)
        os.kill(os.getpid(), sig)
        time.sleep(1)
    os._exit(os.WEXITSTATUS(status) if os.WIFEXITED(status) else 1)


def report_progress(done: int, total: int) -> None:
    """Tell the parent of this sandboxed call that ``done`` of ``total`` units are finished (``run_limited``'s
    ``progress``); outside a sandboxed worker, or when the parent does not listen, it does nothing."""
    if _PROGRESS_CONN is not None:
        _PROGRESS_CONN.send_bytes(json.dumps({"status": "progress", "done": int(done), "total": int(total)}).encode())


def _work(conn, fn, args, kwargs, limits) -> None:
    """The worker: set the limits, call the function, send its result (or what stopped it) as one message,
    after any progress messages the function sent (``report_progress``)."""
    global _PROGRESS_CONN

    def send(msg: dict) -> None:
        conn.send_bytes(json.dumps(msg).encode("utf-8"))

    try:
        limit_this_process(limits)
    except Exception as exc:
        send({"status": "error", "type": type(exc).__name__, "message": f"cannot set the limits: {exc}"})
        return
    if limits.get("progress"):
        _PROGRESS_CONN = conn
    try:
        msg = {"status": "ok", "result": encode_result(fn(*args, **kwargs))}
    except MemoryError:
        msg = {"status": "memory"}
    except OSError as exc:
        msg = {"status": "fsize"} if exc.errno == errno.EFBIG else \
            {"status": "error", "type": type(exc).__name__, "message": str(exc)}
    except BaseException as exc:  # the child's own error: bad input is one line, a bug keeps its traceback
        import traceback

        text = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        status = "memory" if isinstance(exc, RuntimeError) and "alloc" in text.lower() else "error"
        msg = {"status": status, "type": type(exc).__name__, "message": text,
               "bad_input": isinstance(exc, UserError | FileNotFoundError),
               "traceback": "".join(traceback.format_exception(exc))[-8000:]}
    try:
        send(msg)
    except MemoryError:
        send({"status": "memory"})


# -- the parent ------------------------------------------------------------------------------------------
def _context():
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload([__name__, "robust_rl.security.safe_load"])  # torch, SB3 loaded once
    return ctx


def run_limited(fn, *args, kwargs: dict | None = None, memory_mb: int = 8192, cpu_s: float = 3600,
                fsize_mb: int = 64, wall_s: float | None = None, max_result_mb: int = 64,
                torch_threads: int = 1, quiet: bool = True, drop_caps: bool = True,
                progress: Callable[[int, int], None] | None = None):
    """``fn(*args, **kwargs)`` in a child process under resource limits; its result (JSON values and
    numeric ndarrays) or a one-line :class:`SandboxError`.

    memory_mb: address-space cap (RLIMIT_AS; the interpreter with torch maps about 0.7 GB of it).
    cpu_s: CPU-time cap (RLIMIT_CPU) for the call. fsize_mb: largest file the child may write
    (RLIMIT_FSIZE). wall_s: wall-clock cap enforced by the parent (default 2 cpu_s + 60). quiet: send the
    child's stdout/stderr to /dev/null (a log file over fsize_mb could not be written to anyway).
    drop_caps: as root, drop all capabilities in the child (files it must write should be root's).
    progress: called ``progress(done, total)`` in this process for each :func:`report_progress` of the child.
    """
    for label, value in (("memory_mb", memory_mb), ("cpu_s", cpu_s), ("fsize_mb", fsize_mb),
                         ("max_result_mb", max_result_mb)):
        if not value > 0:
            raise UserError(f"{label} must be > 0, got {value!r}")
    wall_s = 2 * cpu_s + 60 if wall_s is None else wall_s
    limits = {"memory_mb": int(memory_mb), "cpu_s": max(1, int(round(cpu_s))), "fsize_mb": int(fsize_mb),
              "torch_threads": int(torch_threads), "quiet": bool(quiet), "drop_caps": bool(drop_caps),
              "owner_pid": os.getpid(), "progress": progress is not None}
    name = getattr(fn, "__qualname__", repr(fn))
    ctx = _context()
    server = _forkserver_pid()
    if server is not None:
        limits["forkserver_pid"] = server
    receiver, sender = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child, args=(sender, fn, args, kwargs or {}, limits))  # not daemonic: may fork
    try:
        proc.start()
    except (AttributeError, TypeError, ValueError) as exc:  # fn or its arguments cannot be pickled
        raise TypeError(f"cannot start {name} in the sandbox ({type(exc).__name__}); pass a module-level "
                        "function and plain arguments") from None
    finally:
        sender.close()
    msg = None
    try:
        msg = _receive(proc, receiver, time.monotonic() + wall_s, int(max_result_mb * (1 << 20)), name, wall_s,
                       progress)
        if msg is None:  # the worker died without a result: let the supervisor exit as it did (the limit)
            proc.join(timeout=10)
    finally:  # on a limit, an error or Ctrl-C nothing is left to wait for; either way no straggler survives
        receiver.close()
        if msg is None or msg.get("status") != "ok":
            _kill_group(proc)
        proc.join(timeout=10)
        _kill_group(proc)
        proc.join()
    if msg is None:
        raise _death(proc.exitcode, name, limits)
    return _outcome(msg, name, limits)


def _forkserver_pid() -> int | None:
    """The pid of this process's forkserver (started now if it is not running), or None if unknown."""
    try:
        from multiprocessing import forkserver

        forkserver.ensure_running()
        pid = getattr(forkserver._forkserver, "_forkserver_pid", None)
        return int(pid) if pid else None
    except (AttributeError, OSError, ValueError):
        return None


def _kill_group(proc) -> None:
    """SIGKILL the child's process group (the child and whatever it started)."""
    for kill in (lambda: os.killpg(proc.pid, signal.SIGKILL), proc.kill):
        try:
            kill()
        except (ProcessLookupError, PermissionError, OSError):
            pass


def _receive(proc, receiver, deadline: float, max_bytes: int, name: str, wall_s: float,
             progress: Callable[[int, int], None] | None = None) -> dict | None:
    """The child's final message (None when it died without one); progress messages before it go to
    ``progress``, counts read as integers and anything else in them ignored."""
    while True:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            raise SandboxError(f"sandboxed {name} stopped: wall-clock limit of {wall_s:g} s exceeded", "wall")
        ready = wait([receiver, proc.sentinel], timeout=remaining)
        if receiver in ready or (ready and receiver.poll()):
            try:
                raw = receiver.recv_bytes(max_bytes)
            except EOFError:
                return None
            except OSError:  # longer than max_bytes
                raise SandboxError(f"sandboxed {name} stopped: its result is over {max_bytes >> 20} MiB",
                                   "result") from None
            msg = json.loads(raw.decode("utf-8"))
            if isinstance(msg, dict) and msg.get("status") == "progress":
                done, total = msg.get("done"), msg.get("total")
                if progress is not None and all(isinstance(x, int) and not isinstance(x, bool) for x in (done, total)):
                    progress(done, total)
                continue
            return msg
        if proc.sentinel in ready:
            return None


def _death(exitcode: int | None, name: str, limits: dict) -> SandboxError:
    if exitcode is not None and exitcode < 0:
        sig = -exitcode
        if sig in (signal.SIGXCPU, signal.SIGKILL):
            what = f"CPU time limit of {limits['cpu_s']} s exceeded" if sig == signal.SIGXCPU else \
                "killed by SIGKILL (CPU hard limit, or the out-of-memory killer)"
            return SandboxError(f"sandboxed {name} stopped: {what}", "cpu" if sig == signal.SIGXCPU else "signal")
        return SandboxError(f"sandboxed {name} died of signal {signal.Signals(sig).name}", "signal")
    return SandboxError(f"sandboxed {name} exited with code {exitcode} without a result", "error")


def _outcome(msg: dict, name: str, limits: dict):
    status = msg.get("status")
    if status == "ok":
        return decode_result(msg.get("result"))
    if status == "memory":
        return_error = f"memory limit of {limits['memory_mb']} MiB (address space) exceeded"
        raise SandboxError(f"sandboxed {name} stopped: {return_error}", "memory")
    if status == "fsize":
        raise SandboxError(f"sandboxed {name} stopped: file size limit of {limits['fsize_mb']} MiB exceeded", "fsize")
    text = str(msg.get("message", "")).splitlines()[0] if msg.get("message") else ""
    if msg.get("bad_input") and text:  # the child's UserError (SandboxError...) or FileNotFoundError: one line as it is
        raise SandboxError(text, "error", msg.get("type"))
    if msg.get("traceback"):  # anything else is a bug in our code: show where it happened
        raise SandboxBug(f"sandboxed {name} failed with {msg.get('type')} (a bug, please report it); the child's "
                         f"traceback:\n{msg['traceback']}")
    raise SandboxError(f"sandboxed {name} failed: {msg.get('type', 'error')}: {text}", "error", msg.get("type"))


def probe_untrusted(model_path: str, *, env_id: str, algo: str, obs_norm: str | None = None,
                    obs: np.ndarray | None = None, deterministic: bool = True) -> dict:
    """Load a submission with :func:`load_untrusted` and return what it does on ``obs`` (run this through
    ``run_limited``): ``{"victim": class name, "algo", "model_sha256", "obs_norm_sha256", "actions"}``."""
    from robust_rl.security.safe_load import load_untrusted

    victim = load_untrusted(model_path, env_id=env_id, algo=algo, obs_norm=obs_norm)
    out = {"victim": type(victim).__name__, "algo": victim.algo, "model_sha256": victim.model_sha256,
           "obs_norm_sha256": victim.obs_norm_sha256}
    if obs is not None:
        out["actions"] = victim.act(np.asarray(obs), deterministic=deterministic)
    return out


__all__ = ["SandboxBug", "SandboxError", "decode_result", "encode_result", "probe_untrusted", "report_progress",
           "run_limited"]
