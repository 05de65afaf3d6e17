"""Robustness to a changed body mass (Tessler et al.'s model-uncertainty test), unattacked, on the same episodes.

Every body's mass of the MuJoCo model is multiplied by each factor (``model.body_mass *= f`` after the env is
built; the inertias are left as they are), and each agent runs deterministic, unattacked episodes on the same
episode seeds (``robust_rl.eval.evaluate.episode_seeds(seed, episodes)``). Reported per agent and factor: the
mean return and, against the first agent (the baseline), the paired difference with its 95% bootstrap CI.
Usage:

    python benchmarks/mass_shift.py --env Hopper-v5 --agents zoo:ppo-Hopper-v5 \
        results/hardening/runs/ppo-prmdp-Hopper-v5-s{0,1,2}/model.zip --json benchmarks/results/mass_shift_hopper.json
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
import torch

from robust_rl.agents import load_agent
from robust_rl.eval.evaluate import episode_seeds
from robust_rl.stats import bootstrap_ci


def returns_under_mass(victim, env_id: str, factor: float, seeds: list[int], max_steps: int = 1000) -> list[float]:
    """The victim's deterministic returns on ``seeds`` with every body mass scaled by ``factor``."""
    env = victim.make_gym_env(env_id)
    model = env.unwrapped.model
    model.body_mass[:] = model.body_mass * float(factor)
    out = []
    try:
        for s in seeds:
            obs, _ = env.reset(seed=int(s))
            total, done, t = 0.0, False, 0
            while not done and t < max_steps:
                a = victim.act(np.asarray(obs)[None], deterministic=True)[0]
                a = np.clip(a, env.action_space.low, env.action_space.high).astype(env.action_space.dtype)
                obs, r, term, trunc, _ = env.step(a)
                total, done, t = total + float(r), term or trunc, t + 1
            out.append(round(total, 3))
    finally:
        env.close()
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="Hopper-v5")
    p.add_argument("--agents", nargs="+", required=True, help="the baseline first (zoo:NAME or a model .zip)")
    p.add_argument("--factors", nargs="+", type=float, default=[0.5, 0.75, 1.0, 1.25, 1.5])
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", default=None)
    args = p.parse_args()
    torch.set_num_threads(1)
    seeds = episode_seeds(args.seed, args.episodes)
    t0, c0 = time.perf_counter(), time.process_time()
    runs = {}
    for agent in args.agents:
        victim = load_agent(agent)
        runs[agent] = {f"{f:g}": returns_under_mass(victim, args.env, f, seeds) for f in args.factors}
    base = args.agents[0]
    table = {}
    for agent in args.agents:
        table[agent] = {}
        for f in args.factors:
            k = f"{f:g}"
            r, b = np.array(runs[agent][k]), np.array(runs[base][k])
            row = {"mean": round(float(r.mean()), 1), "returns": runs[agent][k]}
            if agent != base:
                lo, hi = bootstrap_ci(r - b)
                row["paired_vs_baseline"] = {"mean": round(float((r - b).mean()), 1), "ci95": [round(lo, 1),
                                                                                              round(hi, 1)]}
            table[agent][k] = row
    report = {"env_id": args.env, "baseline": base, "factors": args.factors, "episodes": args.episodes,
              "seed": args.seed, "what": "every body's mass x factor, inertias unchanged; deterministic, unattacked",
              "agents": table, "cpu_s": round(time.process_time() - c0, 1),
              "wall_s": round(time.perf_counter() - t0, 1), "load_average": list(os.getloadavg())}
    print(f"| agent | {' | '.join(f'mass x{f:g}' for f in args.factors)} |")
    print("|---|" + "---:|" * len(args.factors))
    for agent, rows in table.items():
        cells = []
        for f in args.factors:
            row = rows[f"{f:g}"]
            d = row.get("paired_vs_baseline")
            cells.append(f"{row['mean']:.1f}" + (f" ({d['mean']:+.1f} [{d['ci95'][0]:+.1f}, {d['ci95'][1]:+.1f}])"
                                                  if d else ""))
        print(f"| {agent} | {' | '.join(cells)} |")
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
