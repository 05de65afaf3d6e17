"""The CPU of env servers and their forked copies reaches the process that started them (``env_server_cpu``).

Before the servers waited for their children (they ignored SIGCHLD, so the kernel reaped them), a leaderboard
cell's ``env_server_cpu_s`` counted the zygote's start-up only: the steps a server ran were lost. Here the same
work runs in a server and in this process; the server's share must show up in ``env_server_cpu``. Each case runs
in a fresh interpreter: ``env_server_cpu`` closes that process's zygote, which the other tests of a pytest worker
share.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

SCRIPT = r"""
import json, sys, time
import gymnasium as gym
import numpy as np
from robust_rl.envs.remote import RemoteEnv, env_server_cpu

ENV, STEPS, FORK = "LunarLanderContinuous-v3", int(sys.argv[1]), sys.argv[2] == "fork"

def steps(env, n):
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    for _ in range(n):
        _o, _r, term, trunc, _ = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
        if term or trunc:
            env.reset(seed=1)

def server_delta(n):
    before = env_server_cpu()
    env = RemoteEnv(ENV)
    target = env.rr_fork() if FORK else env  # a forked copy: a child of the server, not of the zygote
    steps(target, n)
    if FORK:
        target.close()
    env.close()
    return env_server_cpu() - before

local = gym.make(ENV)
c0 = time.process_time()
steps(local, STEPS)
inproc = time.process_time() - c0  # the same steps, here
local.close()
idle, busy = server_delta(0), server_delta(STEPS)
print(json.dumps({"inproc": inproc, "idle": idle, "busy": busy}))
"""


@pytest.mark.parametrize("where", ["server", "fork"])
def test_env_server_steps_are_counted(where) -> None:
    out = subprocess.run([sys.executable, "-c", SCRIPT, "3000", where], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    r = json.loads(out.stdout.strip().splitlines()[-1])
    # both deltas include a fresh zygote's start-up; only the second ran the steps, which cost about `inproc` anywhere
    assert r["busy"] - r["idle"] >= 0.5 * r["inproc"], r
