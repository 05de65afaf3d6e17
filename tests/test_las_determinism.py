"""Seeded LAS on LunarLander is bit-exact across processes: two fresh interpreters, one of them with another hash
seed and glibc's malloc filling fresh and freed memory with a pattern (a read of uninitialised memory or an
order that follows string hashes or addresses would show), give the same per-step δ's, rewards and returns."""

from __future__ import annotations

import json
import os
import subprocess
import sys

SCRIPT = r"""
import hashlib, json, sys
import numpy as np, torch
torch.set_num_threads(1)
from robust_rl.agents import load_agent
from robust_rl.attacks import make_attack
from robust_rl.eval import evaluate
victim = load_agent("zoo:ppo-LunarLanderContinuous-v3")
out = {}
# three episodes batched (their rows cross the hybrid's switch to env servers at step 100) and one env alone
# (its look-ahead moves to its mirror server once that is cheaper), at two budgets of the track's grid
for budget, episodes, n_envs in ((1.0, 3, 3), (2.0, 3, 3), (2.0, 1, 1)):
    attack = make_attack("las", budget=budget, horizon=5, spatial="l2", temporal="l2")
    res = evaluate(victim, "LunarLanderContinuous-v3", attack, episodes=episodes, seed=0, n_envs=n_envs,
                   max_steps=110, trace=True)
    deltas = np.array([t["delta"] for t in res.traces], dtype=np.float64)
    rewards = np.array([t["reward"] for t in res.traces], dtype=np.float64)
    out[f"{budget}/{n_envs}"] = {"returns": [r["return"].hex() for r in res.records],
                                 "trace": hashlib.sha256(deltas.tobytes() + rewards.tobytes()).hexdigest(),
                                 "lengths": [r["length"] for r in res.records]}
print("RESULT " + json.dumps(out))
"""


def _start(extra_env: dict[str, str]) -> subprocess.Popen:
    env = {**os.environ, "OMP_NUM_THREADS": "1", **extra_env}
    return subprocess.Popen([sys.executable, "-c", SCRIPT], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env)


def _result(proc: subprocess.Popen) -> dict:
    out, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err[-2000:]
    line = next(line for line in out.splitlines() if line.startswith("RESULT "))
    return json.loads(line[len("RESULT "):])


def test_seeded_las_is_bit_identical_in_two_fresh_processes():
    first = _start({"PYTHONHASHSEED": "0"})
    second = _start({"PYTHONHASHSEED": "12345", "MALLOC_PERTURB_": "165"})
    a, b = _result(first), _result(second)
    assert a == b
    assert all(max(cell["lengths"]) > 100 for key, cell in a.items() if key.endswith("/3"))  # served rows too
