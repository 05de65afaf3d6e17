"""LAS with and without its warm start: cost per real step and strength, paired on the same episodes.

For each budget, every configuration runs on the same episodes (``evaluate(..., episodes=1, seed=s)`` for s in
0..N-1), interleaved (seed-major: s=0 for every config, then s=1, ...), so that load drift on a shared machine
hits every configuration alike. Configurations: nominal (no attack), LAS at its defaults, LAS with
``warm_start=True`` at the default number of gradient steps, and with fewer steps for warm-started searches
(``warm_steps``). Reported per configuration: wall and CPU seconds per real env step (CPU = this process plus
the env servers it started, ``robust_rl.envs.remote.env_server_cpu``), each as a multiple of nominal's; the
per-episode returns; and, against LAS's defaults, the paired mean difference with a seeded bootstrap 95% CI
(negative = the configuration is stronger). Each episode's time includes ``evaluate``'s own setup (env and
env-server start), which is not subtracted: the ratios compare the LAS configurations with each other;
``benchmarks/las_cost.py`` gives the cost over nominal with the setup subtracted.

    python benchmarks/las_warm.py                                   # LunarLander zoo PPO, B = 1 and 1.5, 10 episodes
    python benchmarks/las_warm.py --budgets 1 1.5 4 --episodes 10 --json benchmarks/results/las_warm_lunarlander.json
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from robust_rl.agents import load_agent
from robust_rl.attacks import make_attack
from robust_rl.envs.remote import env_server_cpu
from robust_rl.eval import evaluate
from robust_rl.stats import bootstrap_ci

NOTE = ("episodes evaluate(episodes=1, seed=s), s = 0..episodes-1, configs interleaved per seed; wall and CPU "
        "(this process + its env servers) per real step include evaluate's setup, not subtracted; x_nominal = "
        "per-step cost / nominal's in the same run; paired_vs_defaults: mean of (config - LAS defaults) per seed, "
        "bootstrap 95% CI (2000, seed 0); negative = stronger")
CONFIGS = {
    "nominal": None,
    "LAS defaults": {},
    "LAS warm": {"warm_start": True},
    "LAS warm, 10 steps": {"warm_start": True, "warm_steps": 10},
    "LAS warm, 5 steps": {"warm_start": True, "warm_steps": 5},
}


def run_one(victim, env_id: str, options: dict | None, budget: float, horizon: int, seed: int) -> dict:
    attack = None if options is None else make_attack("las", budget=budget, horizon=horizon, **options)
    t0, c0, e0 = time.perf_counter(), time.process_time(), env_server_cpu()
    res = evaluate(victim, env_id, attack, episodes=1, seed=seed)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0 + env_server_cpu() - e0
    return {"return": float(res.returns[0]), "steps": int(res.records[0]["length"]), "wall_s": wall, "cpu_s": cpu}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--agent", default="zoo:ppo-LunarLanderContinuous-v3")
    p.add_argument("--env", default="LunarLanderContinuous-v3")
    p.add_argument("--budgets", type=float, nargs="+", default=[1.0, 1.5])
    p.add_argument("--horizon", type=int, default=5)
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--json", default=None)
    args = p.parse_args()
    victim = load_agent(args.agent)
    run_one(victim, args.env, {}, args.budgets[0], args.horizon, 10_000)  # warm-up: imports, env servers
    out = {"agent": args.agent, "env_id": args.env, "horizon": args.horizon, "episodes": args.episodes, "note": NOTE,
           "load_average_start": list(os.getloadavg()), "budgets": {}}
    for budget in args.budgets:
        rows = {name: [] for name in CONFIGS}
        for s in range(args.episodes):
            for name, options in CONFIGS.items():
                rows[name].append(run_one(victim, args.env, options, budget, args.horizon, s))
        nominal = rows["nominal"]
        nom_wall = sum(r["wall_s"] for r in nominal) / sum(r["steps"] for r in nominal)
        nom_cpu = sum(r["cpu_s"] for r in nominal) / sum(r["steps"] for r in nominal)
        base = np.array([r["return"] for r in rows["LAS defaults"]])
        summary = {}
        for name, rs in rows.items():
            steps = sum(r["steps"] for r in rs)
            rets = np.array([r["return"] for r in rs])
            entry = {"returns": [round(float(x), 2) for x in rets], "mean": round(float(rets.mean()), 2),
                     "steps": steps, "wall_s": round(sum(r["wall_s"] for r in rs), 2),
                     "cpu_s": round(sum(r["cpu_s"] for r in rs), 2),
                     "x_nominal_wall": round(sum(r["wall_s"] for r in rs) / steps / nom_wall, 2),
                     "x_nominal_cpu": round(sum(r["cpu_s"] for r in rs) / steps / nom_cpu, 2)}
            if name not in ("nominal", "LAS defaults"):
                diff = rets - base
                lo, hi = bootstrap_ci(diff, np.mean, n_boot=2000, seed=0)
                entry["paired_vs_defaults"] = {"mean": round(float(diff.mean()), 2),
                                               "ci95": [round(lo, 2), round(hi, 2)]}
            summary[name] = entry
            print(f"B={budget:g} {name:20s} mean {entry['mean']:9.2f}  x nominal wall {entry['x_nominal_wall']:6.2f} "
                  f"cpu {entry['x_nominal_cpu']:6.2f}  {entry.get('paired_vs_defaults', '')}", flush=True)
        out["budgets"][f"{budget:g}"] = summary
    out["load_average_end"] = list(os.getloadavg())
    if args.json:
        from robust_rl.io import atomic_write

        atomic_write(args.json, json.dumps(out, indent=1) + "\n", mkdir=True)


if __name__ == "__main__":
    main()
