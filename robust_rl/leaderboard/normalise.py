"""Per-env normalisation constants of the leaderboard: ``(R - R_low) / (R_ref - R_low)``.

``R_low`` is the mean return of a uniform random policy, measured once by :func:`measure_random_return`
(``python -m robust_rl.leaderboard.normalise ENV_ID ...`` prints the records committed in
``constants.json``). ``R_ref`` is the best zoo agent's clean return on that env, read from the zoo cards
(100 episodes, deterministic, evaluation seed 0). Both are fixed for a protocol version: a new measurement
means a new protocol version, never a silent change.
"""

from __future__ import annotations

import json
import sys
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from robust_rl.errors import UserError

__all__ = ["CONSTANTS_FILE", "constants", "normalise", "measure_random_return"]

CONSTANTS_FILE = Path(__file__).with_name("constants.json")


@cache
def _table() -> dict[str, Any]:
    return json.loads(CONSTANTS_FILE.read_text())


def constants(env_id: str) -> dict[str, Any]:
    """The record of ``env_id``: ``r_low``, ``r_ref`` and how each was obtained."""
    envs = _table()["envs"]
    if env_id not in envs:
        raise UserError(f"no normalisation constants for env {env_id!r} (known: {', '.join(sorted(envs))}); "
                         f"measure R_low with `python -m robust_rl.leaderboard.normalise {env_id}` and add it "
                         f"to {CONSTANTS_FILE.name} under a new protocol version")
    return envs[env_id]


def normalise(env_id: str, returns: Any) -> np.ndarray:
    """``(R - R_low) / (R_ref - R_low)`` elementwise: 0 is a random policy, 1 the best zoo agent's clean return."""
    c = constants(env_id)
    return (np.asarray(returns, dtype=float) - c["r_low"]) / (c["r_ref"] - c["r_low"])


def measure_random_return(env_id: str, *, episodes: int = 100, seed: int = 0) -> dict[str, Any]:
    """Mean return of a uniform random policy over ``episodes`` fixed seeds (``episode_seeds(seed, episodes)``).

    Episode ``i`` resets with seed ``s_i`` and draws its actions from ``np.random.default_rng(s_i)``, uniform
    in the action box; episodes end at termination or the env's own time limit.
    """
    import gymnasium as gym

    from robust_rl.eval.evaluate import episode_seeds

    returns, lengths = [], []
    env = gym.make(env_id)
    try:
        low, high = env.action_space.low, env.action_space.high
        for s in episode_seeds(seed, episodes):
            rng = np.random.default_rng(s)
            env.reset(seed=s)
            total, n, done = 0.0, 0, False
            while not done:
                _, r, term, trunc, _ = env.step(rng.uniform(low, high).astype(env.action_space.dtype))
                total, n, done = total + float(r), n + 1, term or trunc
            returns.append(total)
            lengths.append(n)
    finally:
        env.close()
    a = np.asarray(returns)
    return {"r_low": float(a.mean()), "r_low_std": float(a.std(ddof=1)), "r_low_episodes": episodes,
            "r_low_seed": seed, "r_low_mean_length": float(np.mean(lengths)),
            "r_low_policy": "uniform random in the action box, np.random.default_rng(episode seed)"}


if __name__ == "__main__":  # python -m robust_rl.leaderboard.normalise ENV_ID ...
    for env_id in sys.argv[1:]:
        print(json.dumps({env_id: measure_random_return(env_id)}), flush=True)
