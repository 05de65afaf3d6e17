"""Memory (previous executed action in the observation) on a recipe, over training seeds and a budget grid.

The longer sequel of ``benchmarks/memory_ab.py``: the same two arms — the recipe as it is
("plain") and the recipe with ``prev_action: true`` started from the vanilla network with zero input columns
for the appended action ("memory", so both arms start from exactly the vanilla policy) — trained for the
recipe's full length on each of ``--seeds``, then evaluated on the same episode seeds at every budget of
``--budgets``: nominal, random (b = B/√H) and a universal perturbation fitted against each agent at that budget
(threat suite options, fit seeds disjoint from the evaluation seeds). Reuses ``memory_ab``'s helpers.

    python benchmarks/memory_grid.py --recipe train/ppo-bias.yaml --seeds 0 1 --budgets 1 1.5 3 \
        --out results/memory-lunarlander/bias-grid

Output (atomic, resumable: finished (arm, seed) cells are kept): ``<out>/result.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from memory_ab import ENV, evaluate_arm, memory_init  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recipe", default="train/ppo-bias.yaml")
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1])
    ap.add_argument("--budgets", nargs="+", type=float, default=[1.0, 1.5, 3.0])
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--eval-seed", type=int, default=0)
    ap.add_argument("--timesteps", type=int, default=None, help="override the recipe's n_timesteps")
    ap.add_argument("--out", default="results/memory-lunarlander/bias-grid")
    ap.add_argument("--runs", default="runs/memory-grid")
    args = ap.parse_args()

    from robust_rl.agents import load_agent
    from robust_rl.attacks.threat import load_threat
    from robust_rl.envs.prev_action import PrevActionPipeline
    from robust_rl.train import train
    from robust_rl.train.recipes import load_recipe_file

    out, runs = Path(args.out), Path(args.runs)
    out.mkdir(parents=True, exist_ok=True)
    runs.mkdir(parents=True, exist_ok=True)
    data = load_recipe_file(args.recipe)
    entry = {**(data.get("default") or {}), **data[ENV]}
    entry["eval_freq"] = 10**9
    arms = {"plain": dict(entry), "memory": {**entry, "prev_action": True,
                                              "init_from": str(memory_init(runs).resolve())}}
    threat = load_threat("action-l2l2-h5")
    path = out / "result.json"
    result = json.loads(path.read_text()) if path.is_file() else {
        "env_id": ENV, "recipe": args.recipe, "budgets": args.budgets, "episodes": args.episodes,
        "eval_seed": args.eval_seed, "threat": threat.name, "cells": {}}
    for seed in args.seeds:
        for name, hp in arms.items():
            key = f"{name}-s{seed}"
            if key in result["cells"]:
                continue
            recipe = runs / f"{name}.yaml"
            recipe.write_text(yaml.safe_dump({ENV: hp}))
            t0 = time.perf_counter()
            run = train(recipe, ENV, seed=seed, timesteps=args.timesteps, out=runs, name=key, progress=False)
            cell = {"run": run.name, "train_wall_s": round(time.perf_counter() - t0, 1),
                    "done": json.loads((run / "done.json").read_text()), "budgets": {}}
            victim = load_agent(str(run / "model.zip"), "ppo")
            if name == "memory":
                victim.obs_pipeline = PrevActionPipeline()
            for b in args.budgets:
                cell["budgets"][f"{b:g}"] = evaluate_arm(victim, b, threat, args.episodes, args.eval_seed)
                print(key, f"B={b:g}", {k: round(cell["budgets"][f"{b:g}"][k], 1)
                                        for k in ("nominal", "random", "universal")}, flush=True)
            cell["loadavg"] = [round(x, 2) for x in os.getloadavg()]
            result["cells"][key] = cell
            tmp = out / "result.tmp"
            tmp.write_text(json.dumps(result, indent=1))
            os.replace(tmp, path)
    for b in args.budgets:
        row = []
        for name in arms:
            uni = [result["cells"][f"{name}-s{s}"]["budgets"][f"{b:g}"]["universal"] for s in args.seeds
                   if f"{name}-s{s}" in result["cells"]]
            row.append(f"{name} universal {np.round(uni, 1).tolist()}")
        print(f"B={b:g}: " + "; ".join(row))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
