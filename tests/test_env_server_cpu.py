"""The CPU of env servers and their forked copies reaches the process that started them (``env_server_cpu``).

Before the servers waited for their children (they ignored SIGCHLD, so the kernel reaped them), a leaderboard
cell's ``env_server_cpu_s`` counted the zygote's start-up only: the steps a server ran were lost. Here the same
work runs in a server and in this process; the server's share must show up in ``env_server_cpu``.
"""

from __future__ import annotations

import time

import numpy as np

from robust_rl.envs.remote import RemoteEnv, env_server_cpu

ENV = "LunarLanderContinuous-v3"
STEPS = 3000


def _steps(env, n: int) -> None:
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    for _ in range(n):
        _obs, _r, term, trunc, _ = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
        if term or trunc:
            env.reset(seed=1)


def _server_delta(n: int, *, fork: bool) -> float:
    before = env_server_cpu()
    env = RemoteEnv(ENV)
    target = env.rr_fork() if fork else env  # a forked copy: a child of the server, not of the zygote
    _steps(target, n)
    if fork:
        target.close()
    env.close()
    return env_server_cpu() - before


def test_env_server_steps_are_counted() -> None:
    import gymnasium as gym

    local = gym.make(ENV)
    c0 = time.process_time()
    _steps(local, STEPS)
    inproc = time.process_time() - c0  # the same steps, here
    local.close()
    idle, busy = _server_delta(0, fork=False), _server_delta(STEPS, fork=False)
    # both include a fresh zygote's start-up; only the second ran the steps, which cost about `inproc` anywhere
    assert busy - idle >= 0.5 * inproc, (busy, idle, inproc)


def test_forked_copies_are_counted_too() -> None:
    import gymnasium as gym

    local = gym.make(ENV)
    c0 = time.process_time()
    _steps(local, STEPS)
    inproc = time.process_time() - c0
    local.close()
    idle, busy = _server_delta(0, fork=True), _server_delta(STEPS, fork=True)
    assert busy - idle >= 0.5 * inproc, (busy, idle, inproc)
