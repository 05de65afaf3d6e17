"""Reaping exited child processes, so that their CPU time counts in the parent's ``RUSAGE_CHILDREN``.

The env servers' zygote, the servers and their forked copies each wait for their own children
(``robust_rl.envs._server``), and so does the process that measures them (``robust_rl.envs.remote.env_server_cpu``):
a child the kernel reaps on its own (SIGCHLD ignored) or that init adopts takes its CPU time with it.
"""

from __future__ import annotations

import os
import time

__all__ = ["reap_children"]


def reap_children(wait_s: float = 0.0) -> None:
    """Reap every child that has exited; with ``wait_s`` > 0, keep waiting up to that many seconds for the
    others to exit too. Returns at once when the process has no children left."""
    deadline = time.monotonic() + wait_s
    while True:
        try:
            pid, _status = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return
        if pid == 0:
            if time.monotonic() >= deadline:
                return
            time.sleep(0.002)
