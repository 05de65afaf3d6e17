"""Train a plain stable-baselines3 agent (default hyperparameters) for the leaderboard's non-zoo entries.

    python results/leaderboard-agents/train_sb3.py sac LunarLanderContinuous-v3 50000 0
writes results/leaderboard-agents/<algo>-<env>/model.zip and card.json (the command, timesteps, seed, wall time).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import gymnasium as gym
import torch
from stable_baselines3 import SAC, TD3

ALGOS = {"sac": SAC, "td3": TD3}


def main(algo: str, env_id: str, timesteps: int, seed: int) -> Path:
    torch.set_num_threads(1)
    out = Path(__file__).resolve().parent / f"{algo}-{env_id}"
    out.mkdir(parents=True, exist_ok=True)
    model = ALGOS[algo]("MlpPolicy", gym.make(env_id), seed=seed, verbose=0)
    t0 = time.perf_counter()
    model.learn(total_timesteps=timesteps)
    model.save(out / "model.zip")
    card = {"name": f"{algo}-{env_id}", "algo": algo, "env_id": env_id, "timesteps": timesteps, "seed": seed,
            "hyperparameters": "stable-baselines3 defaults, MlpPolicy", "wall_s": round(time.perf_counter() - t0, 1),
            "command": f"python results/leaderboard-agents/train_sb3.py {algo} {env_id} {timesteps} {seed}"}
    (out / "card.json").write_text(json.dumps(card, indent=1) + "\n")
    return out


if __name__ == "__main__":
    a, e, n, s = sys.argv[1:5]
    print(main(a, e, int(n), int(s)))
