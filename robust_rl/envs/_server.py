"""Env server: a small torch-free process that holds one gymnasium env and can fork exact copies of itself.

Box2D worlds have no state API and refuse ``deepcopy``; ``os.fork`` of the process that holds the world is
an exact O(1) copy of everything (Box2D's C memory, the wrappers, the RNGs). The layout is:

    main process --(socket)--> zygote  (``python -m robust_rl.envs._server FD``; imports gymnasium + Box2D)
        "make"  -> zygote forks a server holding a fresh env, passes the server's socket back (SCM_RIGHTS)
    main process --(socket)--> server (one env)
        "reset" / "step" / "attr" / "close"
        "replay" -> reset with a recorded RNG state and seed, re-apply the actions (``HybridExactEnv``)
        "fork"  -> the server forks; the child is an exact copy serving on a new socket, passed back
        "rollout" -> K closed-loop rollouts from the current state, one forked copy each (numpy policy)
        "steplook" -> a step, then a forked copy runs the nominal look-ahead from the new state and replies
        "shadow" -> the same for a mirror of an env that the caller steps in-process (``HybridExactEnv``)

Messages are length-prefixed pickles (``_wire``). This module must never import torch (fork-safety, start-up time).
"""

from __future__ import annotations

import os
import pickle
import signal
import socket
import sys
import traceback

from robust_rl.envs._children import reap_children
from robust_rl.envs._lookahead import Spares
from robust_rl.envs._numpy_loop import closed_loop_rollout
from robust_rl.envs._wire import recv_msg, send_fd, send_msg


def _fork_child(sock: socket.socket) -> socket.socket | None:
    """Fork this process. In the child returns the child's new socket; in the parent passes the peer end
    back over ``sock`` and returns None."""
    mine, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
    pid = os.fork()
    if pid == 0:
        sock.close()
        theirs.close()
        return mine
    mine.close()
    send_fd(sock, theirs.fileno())
    theirs.close()
    send_msg(sock, ("ok", pid))
    return None


def _rollout_child(env, obs, spec, deltas, gamma, record, cast, wfd) -> None:
    """In a forked copy: one closed-loop rollout, its result pickled to ``wfd``; never returns."""
    try:
        out = ("ok", closed_loop_rollout(env, obs, spec, deltas, gamma, record, cast))
    except Exception as exc:  # pragma: no cover - reported to the caller
        out = ("err", f"{type(exc).__name__}: {exc}")
    with os.fdopen(wfd, "wb") as fh:
        pickle.dump(out, fh, protocol=pickle.HIGHEST_PROTOCOL)
    os._exit(0)


def _rollouts(env, obs, spec, deltas, gamma, record, cast):
    """One forked copy per candidate (they run concurrently), results in candidate order."""
    readers = []
    for cand in deltas:
        r, w = os.pipe()
        pid = os.fork()
        if pid == 0:
            os.close(r)
            for fh in readers:
                fh.close()
            _rollout_child(env, obs, spec, cand, gamma, record, cast, w)
        os.close(w)
        readers.append(os.fdopen(r, "rb"))
    results = []
    for fh in readers:
        with fh:
            status, value = pickle.load(fh)
        if status != "ok":
            raise RuntimeError(value)
        results.append(value)
    return results


def _serve_env(sock: socket.socket, env, obs=None) -> None:
    """Command loop of one env server (and of every forked copy of it). ``obs``: the env's last observation
    (for rollouts that start from the current state)."""
    specs: dict = {}  # policy specs sent with ``steplook``/``shadow``, by the caller's token (forks inherit them)
    spares = Spares()  # pre-forked copies for the next look-ahead (``_lookahead``)
    while True:
        try:
            msg = recv_msg(sock)
        except (EOFError, ConnectionError, OSError):
            break
        cmd = msg[0]
        try:
            if cmd == "step":
                obs, reward, terminated, truncated, info = env.step(msg[1])
                spares.clear()  # (a plain step: no look-aheads wanted)
                send_msg(sock, ("ok", (obs, float(reward), bool(terminated), bool(truncated), info)))
            elif cmd in ("steplook", "shadow"):  # (action, steps, token, spec or None, prefork): step + look-ahead
                obs = spares.step_and_look(sock, env, specs, msg)
            elif cmd == "reset":
                spares.clear()
                reply = env.reset(seed=msg[1], options=msg[2])
                obs = reply[0]
                send_msg(sock, ("ok", reply))
            elif cmd == "rollout":  # (spec, deltas (K, L, d), gamma, record, cast): K closed-loop rollouts
                if obs is None:
                    raise ValueError("rollout before the first reset")
                _cmd, spec, deltas, gamma, record, cast = msg
                send_msg(sock, ("ok", _rollouts(env, obs, spec, deltas, gamma, record, cast)))
            elif cmd == "replay":  # (rng state before reset, seed, options, actions): rebuild an episode exactly
                _cmd, rng_state, seed, options, actions = msg
                env.unwrapped.np_random.bit_generator.state = rng_state
                obs = env.reset(seed=seed, options=options)[0]
                for action in actions:
                    obs = env.step(action)[0]
                spares.clear(len(actions))
                send_msg(sock, ("ok", len(actions)))
            elif cmd == "fork":
                child = _fork_child(sock)
                if child is not None:
                    sock = child
                    spares.clear(spares.steps)  # the original's spares, not this copy's
            elif cmd == "attr":
                target = env
                for part in msg[1].split("."):
                    target = getattr(target, part)
                send_msg(sock, ("ok", target(*msg[2], **msg[3]) if msg[4] else target))
            elif cmd == "close":  # no reply: the caller has already let go of its end
                break
            else:
                send_msg(sock, ("err", f"unknown command {cmd!r}"))
        except (BrokenPipeError, ConnectionError):
            break
        except Exception as exc:  # report to the caller, keep serving
            try:
                send_msg(sock, ("err", f"{type(exc).__name__}: {exc}", traceback.format_exc()))
            except OSError:
                break
    reap_children(EXIT_REAP_S)  # copies closed just before: wait for them, so their CPU goes up with ours
    os._exit(0)  # no env.close(): a forked copy must not tear down state it shares with its parent


def _zygote(sock: socket.socket) -> None:
    import gymnasium as gym

    # Pre-import the simulators so that every forked server starts warm.
    for mod in ("gymnasium.envs.box2d", "gymnasium.envs.classic_control", "robust_rl.envs._lookahead"):
        try:
            __import__(mod)
        except Exception:  # pragma: no cover - optional simulators
            pass
    while True:
        try:
            msg = recv_msg(sock)
        except (EOFError, ConnectionError, OSError):
            return
        if msg[0] == "import":  # --gym-packages: modules whose import registers custom envs
            try:
                sys.path.extend(p for p in msg[2] if p not in sys.path)  # found where the main process finds them
                for name in msg[1]:
                    __import__(name)
                send_msg(sock, ("ok",))
            except Exception as exc:
                send_msg(sock, ("err", f"zygote: cannot import a --gym-packages module: {type(exc).__name__}: {exc}"))
            continue
        if msg[0] != "make":
            send_msg(sock, ("err", f"zygote: unknown command {msg[0]!r}"))
            continue
        _cmd, env_id, kwargs = msg
        try:
            env = gym.make(env_id, **kwargs)
        except Exception as exc:
            send_msg(sock, ("err", f"{type(exc).__name__}: {exc}"))
            continue
        child = _fork_child(sock)
        if child is not None:  # the env server
            _serve_env(child, env)
        env.close()


def _reap(_signum=None, _frame=None) -> None:
    """The SIGCHLD handler of the zygote, the env servers and their forked copies (inherited through fork): wait
    for every exited child, so its CPU time adds to this process's ``RUSAGE_CHILDREN`` and, when this process is
    waited in turn, to its parent's, up to the process that started the env servers
    (``robust_rl.envs.remote.env_server_cpu``)."""
    reap_children()


EXIT_REAP_S = 1.0
"""How long a server that is shutting down waits for its exiting forked copies (their CPU is lost otherwise:
an orphan is reaped by init). Copies still serving a client after that are left to finish on their own."""


def main() -> None:
    signal.signal(signal.SIGCHLD, _reap)  # forked copies are waited for, so their CPU is counted upward
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C goes to the main process, which closes us
    sock = socket.socket(fileno=int(sys.argv[1]))
    _zygote(sock)


if __name__ == "__main__":
    main()
