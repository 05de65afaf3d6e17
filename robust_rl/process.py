"""Child processes that die with their parent: the parent-death signal (``prctl``) and its portable fallback.

Standard library only, and nothing imported at load beyond ``os``, ``signal`` and ``sys``: a sweep's progress
Manager process imports this module to call ``die_with_parent`` and should stay small.
"""

from __future__ import annotations

import os
import signal
import sys

PR_SET_PDEATHSIG = 1  # prctl option: the signal this process gets when the thread that forked it exits

__all__ = ["PR_SET_PDEATHSIG", "die_with_parent", "set_parent_death_signal"]


def set_parent_death_signal(sig: int) -> bool:
    """``prctl(PR_SET_PDEATHSIG, sig)``: the kernel sends ``sig`` to this process when the thread that forked
    it exits. Linux only; False where it is not available (then only the caller's own fallback is left)."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def die_with_parent(parent: int | None = None) -> None:
    """Make this process exit when its parent dies (even of SIGKILL): SIGKILL as its parent-death signal on
    Linux, else a daemon thread that notices the re-parenting and calls ``os._exit(1)``.

    ``parent``: the pid of the process that started this one (default: the current parent). When the process
    already has another parent, that one died before the signal was armed: exit at once (``os._exit(1)``); the
    same right after arming it, for a parent that died in between."""
    if parent is None:
        parent = os.getppid()
    elif os.getppid() != parent:
        os._exit(1)
    if set_parent_death_signal(signal.SIGKILL):
        if os.getppid() != parent:  # the parent died before the call took effect
            os._exit(1)
        return
    import threading
    import time

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, daemon=True, name="robust-rl-parent-watch").start()
