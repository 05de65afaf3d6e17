"""Overhead of adversaries in the training loop: PPO steps/s with no adversary, random, MAS and LAS.

Each config trains the same PPO (the zoo recipe's hyperparameters for the env) for ``--timesteps`` steps from
the same initialisation, interleaved over ``--repeats``; ratios to plain training are measured in one run.
``plain (exact envs)`` isolates the cost of the exact-snapshot envs (env servers for Box2D) from that of
the attack itself. Usage:

    python benchmarks/adv_training_cost.py [--env LunarLanderContinuous-v3] [--timesteps 16384] [--repeats 2]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

import torch

from robust_rl.agents.registry import algo_class
from robust_rl.train.adversarial import AdversarialActionVecEnv, build_attack
from robust_rl.train.callbacks import AdversarialTrainingCallback
from robust_rl.train.recipes import resolve_recipe, split_recipe
from robust_rl.train.runner import build_vec_env

CONFIGS = {
    "plain": None,
    "plain (exact envs)": "exact",
    "random in the loop": {"attack": "random", "budget": 4.0, "horizon": 5},
    "MAS in the loop": {"attack": "mas", "budget": 4.0, "horizon": 5},
    "LAS H=5 in the loop": {"attack": "las", "budget": 4.0, "horizon": 5},
}


def _time(env_id: str, adversary, timesteps: int, recipe: str) -> float:
    hp = resolve_recipe(recipe, env_id)
    cls = algo_class(hp.pop("algo"))
    runner, kwargs = split_recipe(hp, cls)
    for key in ("adversary", "init_from"):
        runner.pop(key, None)
    exact = adversary is not None
    venv = build_vec_env(env_id, n_envs=int(runner.get("n_envs", 1)), seed=0, exact=exact)
    callbacks = []
    if isinstance(adversary, dict):
        venv = AdversarialActionVecEnv(venv, build_attack(adversary, seed=0), prob=1.0)
        callbacks.append(AdversarialTrainingCallback(prob=1.0))
    model = cls(env=venv, seed=0, device="cpu", **kwargs)
    t0, c0 = time.perf_counter(), time.process_time()
    model.learn(timesteps, callback=callbacks)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    venv.close()
    return model.num_timesteps / wall, model.num_timesteps / cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="LunarLanderContinuous-v3")
    parser.add_argument("--recipe", default="train/ppo.yaml")
    parser.add_argument("--timesteps", type=int, default=16384)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    torch.set_num_threads(1)
    rates: dict[str, list[float]] = {k: [] for k in CONFIGS}
    cpu_rates: dict[str, list[float]] = {k: [] for k in CONFIGS}
    for _ in range(args.repeats):
        for name, adv in CONFIGS.items():
            wall_rate, cpu_rate = _time(args.env, adv, args.timesteps, args.recipe)
            rates[name].append(wall_rate)
            cpu_rates[name].append(cpu_rate)
            print(f"{name}: {wall_rate:.0f} steps/s (wall), {cpu_rate:.0f} steps per CPU-s", flush=True)
    base, base_cpu = statistics.median(rates["plain"]), statistics.median(cpu_rates["plain"])
    load = os.getloadavg()
    print(f"\n## {args.env}, PPO ({args.recipe}), {args.timesteps} steps x {args.repeats} repeats\n")
    print(f"load average at the end: {', '.join(f'{x:.1f}' for x in load)}; CPU = this process only "
          "(env servers of Box2D envs not included)\n")
    print("| config | steps/s (wall, median) | cost per step vs plain (wall) | cost per step vs plain (CPU) |")
    print("|---|---:|---:|---:|")
    for name in CONFIGS:
        med, med_cpu = statistics.median(rates[name]), statistics.median(cpu_rates[name])
        print(f"| {name} | {med:.0f} | {base / med:.2f}x | {base_cpu / med_cpu:.2f}x |")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps({"env": args.env, "recipe": args.recipe, "timesteps": args.timesteps,
                                               "rates": rates, "cpu_rates": cpu_rates, "load_average": load},
                                              indent=1))


if __name__ == "__main__":
    main()
