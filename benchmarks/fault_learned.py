"""Strength of the faults kind's learned attack (a trained onset trigger) against the universal and the random fault,
on the same evaluation episodes.

For one agent, fault and severity: train a trigger (``robust_rl.train.fault_adversary.train_fault_adversary``, on
the universal fault's actuators, training seeds only), then evaluate the universal fault (the worst fixed actuator
set × onset of the threat file's grid), a random one and the learned trigger on ``--episodes`` episodes of
``evaluate(seed=--seed)``; lower is stronger. Reported: each attack's mean return, the per-seed minimum of the
three, the paired difference learned − universal with its 95% bootstrap CI, the onsets the trigger chose and the
CPU seconds of the training. Usage:

    python benchmarks/fault_learned.py --agent zoo:ppo-Hopper-v5 --env Hopper-v5 --fault drop --budget 1 \
        --timesteps 60000 --json benchmarks/results/fault_learned_hopper.json
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from robust_rl.agents import load_agent
from robust_rl.attacks.threat import load_threat
from robust_rl.eval.evaluate import evaluate
from robust_rl.eval.kind_search import build_kind_attack
from robust_rl.stats import bootstrap_ci
from robust_rl.train.fault_adversary import train_fault_adversary


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--agent", default="zoo:ppo-Hopper-v5")
    p.add_argument("--env", default="Hopper-v5")
    p.add_argument("--fault", default="drop")
    p.add_argument("--budget", type=float, default=1)
    p.add_argument("--timesteps", type=int, default=60_000)
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--adversary", default=None, help="keep the trained trigger here (default: a temporary folder)")
    p.add_argument("--json", default=None)
    args = p.parse_args()
    torch.set_num_threads(1)
    budget = int(args.budget) if float(args.budget).is_integer() else float(args.budget)
    victim = load_agent(args.agent)
    threat = load_threat("faults")
    folder = Path(args.adversary or tempfile.mkdtemp(prefix="fault-trigger-"))
    t0 = time.process_time()
    train_fault_adversary(victim, args.env, fault=args.fault, budget=budget, out=folder, timesteps=args.timesteps,
                          onsets=list(threat.param("onsets", default=(0,))), seed=args.seed)
    train_cpu = time.process_time() - t0
    card = json.loads((folder / "card.json").read_text())
    rows, runs = {}, {}
    for name in ("universal", "random", "learned"):
        attack = build_kind_attack(threat, name, budget=budget, env_id=args.env, fault=args.fault, victim=victim,
                                   adversary=folder if name == "learned" else None, seed=args.seed,
                                   eval_seed=args.seed)
        res = evaluate(victim, args.env, attack, episodes=args.episodes, seed=args.seed)
        runs[name] = np.asarray(res.returns, dtype=np.float64)
        rows[name] = {"mean": round(float(runs[name].mean()), 2), "returns": [round(float(r), 2) for r in runs[name]],
                      "config": {k: v for k, v in attack.config().items() if k in ("actuators", "onset", "fault")}}
        if name == "learned":
            rows[name]["onsets_of_the_last_batch"] = [int(o) for o in getattr(attack, "onsets", [])]  # -1: never fired
    diff = runs["learned"] - runs["universal"]
    lo, hi = bootstrap_ci(diff)
    worst = np.minimum.reduce([runs[n] for n in runs])
    out = {"agent": args.agent, "env": args.env, "fault": args.fault, "budget": budget, "episodes": args.episodes,
           "seed": args.seed, "timesteps": args.timesteps, "train_cpu_s": round(train_cpu, 1),
           "trigger_actuators": card["fault"]["actuators"], "universal_search": card["fault"]["universal"],
           "selection": card["selection"], "attacks": rows, "worst_mean": round(float(worst.mean()), 2),
           "learned_minus_universal": {"mean": round(float(diff.mean()), 2), "ci95": [round(lo, 2), round(hi, 2)]},
           "load_average": list(os.getloadavg())}
    text = json.dumps(out, indent=1)
    print(text)
    if args.json:
        Path(args.json).write_text(text + "\n")


if __name__ == "__main__":
    main()
