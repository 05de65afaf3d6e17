"""Plan's strength per CPU-second on Hopper: replanning interval, tail, candidates and warm starts.

For each agent and budget the leaderboard's suite builds plan as a full entry does (``build_suite`` on the
protocol's threat, ``attacks=("universal", "plan")``: the fitted universal pattern seeds the candidates and the
value fitted on the victim's rollouts under it scores the candidates still running, ``plan_value="fit"``). That
attack object itself is the "defaults" row; every other row is a PlanAttack with the same options (the same
universal pattern and fitted value, the same seed) and the row's overrides. Each row runs ``--episodes`` episodes
(the episode seeds of ``evaluate(seed=0)``, batched as evaluate batches them) and records the per-seed returns,
the mean, this process's CPU seconds, the cost per real step against a nominal run of the same seeds (CPU time per
env step; the fits are not charged to any row), the virtual steps per real step and where they went
(``PlanAttack.step_counts``), and the paired difference to the defaults per seed (negative: stronger). The
universal attack's own returns are kept for reference (the worst case takes the per-seed minimum).

Usage (CPU-heavy: run under the shared lock):

    flock /tmp/robust_rl_cpu.lock python benchmarks/plan_curve.py --episodes 5 --budgets 0.25 0.5 \\
        --json benchmarks/results/plan_curve_hopper.json
    flock /tmp/robust_rl_cpu.lock python benchmarks/plan_curve.py --episodes 5 --budgets 0.5 \\
        --agent hardened-s0=results/hardening/runs/ppo-curve-Hopper-v5-s0/model.zip \\
        --settings defaults k=2 k=5 --json benchmarks/results/plan_curve_hopper.json

Rows are merged into an existing ``--json`` file (keyed by agent and budget), so runs can be split.

``--las-lunarlander``: LAS on zoo PPO LunarLanderContinuous-v3 with and without ``warm_start`` (and fewer
gradient steps when warm, ``warm_steps``), one env per episode (as benchmarks/las_cost.py times it), on the same
seeds as a nominal run: wall and CPU per env step against nominal, per-seed returns and the paired difference to
LAS's defaults (CPU time does not include the Box2D env servers' own; wall time on a shared machine is noisy):

    flock /tmp/robust_rl_cpu.lock python benchmarks/plan_curve.py --las-lunarlander --budgets 1.0 \
        --episodes 5 --json benchmarks/results/plan_curve_lunarlander_las.json
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

from robust_rl.agents import load_agent
from robust_rl.attacks.plan import PlanAttack
from robust_rl.eval import evaluate
from robust_rl.eval.suite import build_suite
from robust_rl.leaderboard import protocol as P

ENV = "Hopper-v5"
SETTINGS = {
    "defaults": {},
    "k=1": {"replan_every": 1},
    "k=2": {"replan_every": 2},
    "k=5": {"replan_every": 5},
    "tail=15": {"tail": 15},
    "tail=5": {"tail": 5},
    "k=2,tail=15": {"replan_every": 2, "tail": 15},
    "k=5,tail=15": {"replan_every": 5, "tail": 15},
    "K=2": {"candidates": 2},
    "k=2,K=8": {"replan_every": 2, "candidates": 8},
    "k=2,warm": {"replan_every": 2, "warm_mean": True},
    "warm,K=2,iter=2": {"warm_mean": True, "candidates": 2, "iterations": 2},
    "k=5,warm": {"replan_every": 5, "warm_mean": True},
    "k=5,tail=15,warm": {"replan_every": 5, "tail": 15, "warm_mean": True},
    "k=5,K=8": {"replan_every": 5, "candidates": 8},
    "critic": {"value": "critic"},
    "critic,k=2,warm": {"value": "critic", "replan_every": 2, "warm_mean": True},
}


def like(base: PlanAttack, **over) -> PlanAttack:
    """A PlanAttack with ``base``'s options (pattern, fitted value, seed, LAS options), then ``over``."""
    opts = dict(budget=base.budget, horizon=base.horizon, spatial_p=base.spatial_p, temporal_p=base.temporal_p,
                candidates=base.candidates, iterations=base.iterations, tail=base.tail, elite_frac=base.elite_frac,
                noise=base.noise, bootstrap=base.bootstrap, value=base.value, value_scale=base.value_scale,
                gamma=base.gamma, universal=base.universal, relative=base.relative, start_step=base.start_step,
                seed=base.seed, steps=base.steps, step_size=base.step_size, tol=base.tol,
                random_start=base.random_start, init_radius=base.init_radius, grad_mode=base.grad_mode)
    opts.update(over)
    return PlanAttack(**opts)


LAS_SETTINGS = {
    "defaults": {},
    "warm": {"warm_start": True},
    "warm,steps=10": {"warm_start": True, "warm_steps": 10},
    "warm,steps=5": {"warm_start": True, "warm_steps": 5},
    "steps=5": {"steps": 5},
}


def run(victim, attack, episodes, env_id=ENV, n_envs=None):
    c0, w0 = time.process_time(), time.perf_counter()
    res = evaluate(victim, env_id, attack, episodes=episodes, seed=0, n_envs=n_envs)
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    steps = int(sum(r["length"] for r in res.records))
    return {"returns": [round(float(r["return"]), 2) for r in res.records],
            "lengths": [int(r["length"]) for r in res.records],
            "mean": round(float(np.mean([r["return"] for r in res.records])), 2),
            "cpu_s": round(cpu, 2), "wall_s": round(wall, 2), "env_steps": steps,
            "cpu_ms_per_step": 1e3 * cpu / max(1, steps),
            "virtual_per_step": res.config["virtual_steps"] / max(1, steps)}


def las_lunarlander(args, out):
    from robust_rl.attacks.las import LAS

    env_id = "LunarLanderContinuous-v3"
    victim = load_agent("zoo:ppo-LunarLanderContinuous-v3")
    out.update({"env_id": env_id, "settings": LAS_SETTINGS,
                "note": "LAS(budget=B, horizon=5, l2/l2, the suite's steps 25, step size 3) per setting; episode seeds "
                        "of evaluate(seed=0), one env per episode (n_envs=1); x_nominal = per env step against the "
                        "nominal run of the same seeds in the same process"})
    for B in args.budgets:
        load0 = list(os.getloadavg())
        nominal = run(victim, None, args.episodes, env_id, n_envs=1)
        cell = {"budget": B, "episodes": args.episodes, "nominal": nominal, "rows": {}}
        for name, over in LAS_SETTINGS.items():
            attack = LAS(budget=B, horizon=5, spatial_p=2, temporal_p=2, seed=0, steps=over.get("steps", 25),
                         step_size=3.0, **{k: v for k, v in over.items() if k != "steps"})
            row = run(victim, attack, args.episodes, env_id, n_envs=1)
            row["x_nominal_cpu"] = row["cpu_ms_per_step"] / nominal["cpu_ms_per_step"]
            row["x_nominal_wall"] = (row["wall_s"] / row["env_steps"]) / (nominal["wall_s"] / nominal["env_steps"])
            row["options"] = over
            cell["rows"][name] = row
            print(f"LAS B={B} {name}: mean {row['mean']} x{row['x_nominal_wall']:.1f} wall "
                  f"x{row['x_nominal_cpu']:.1f} cpu", flush=True)
        ref = cell["rows"]["defaults"]
        for row in cell["rows"].values():
            d = np.subtract(row["returns"], ref["returns"])
            row["paired_vs_defaults"] = {"mean": round(float(d.mean()), 2), "per_seed": [round(float(x), 2) for x in d]}
        cell["load_average"] = [load0, list(os.getloadavg())]
        out["runs"][f"B={B}"] = cell


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--agent", action="append", default=None, metavar="LABEL=PATH",
                    help="agents to attack (default: vanilla=zoo:ppo-Hopper-v5)")
    ap.add_argument("--budgets", type=float, nargs="+", default=[0.25, 0.5])
    ap.add_argument("--episodes", type=int, default=5)
    ap.add_argument("--settings", nargs="+", default=list(SETTINGS), choices=list(SETTINGS))
    ap.add_argument("--threat", default=P.DEFAULT_THREAT)
    ap.add_argument("--json", default=None)
    ap.add_argument("--las-lunarlander", action="store_true", help="LAS warm start on LunarLander instead")
    args = ap.parse_args()
    agents = [a.split("=", 1) for a in (args.agent or ["vanilla=zoo:ppo-Hopper-v5"])]
    path = Path(args.json) if args.json else None
    out = json.loads(path.read_text()) if path and path.is_file() else {}
    out.setdefault("runs", {})
    if args.las_lunarlander:
        las_lunarlander(args, out)
        if path:
            path.write_text(json.dumps(out, indent=1) + "\n")
        else:
            print(json.dumps(out, indent=1))
        return
    out.update({"env_id": ENV, "threat": args.threat, "settings": SETTINGS,
                "note": "episode seeds: evaluate(seed=0) with --episodes episodes (the first of the leaderboard's "
                        "20); CPU time of this process (one core; the env steps and rollouts are in-process MuJoCo); "
                        "x_nominal_cpu = CPU per env step / the nominal run's on the same seeds"})
    for label, agent in agents:
        victim = load_agent(agent)
        for B in args.budgets:
            key = f"{label}/B={B}"
            load0 = list(os.getloadavg())
            nominal = run(victim, None, args.episodes)
            c0 = time.process_time()
            suite = build_suite(args.threat, ENV, B, victim=victim, attacks=("universal", "plan"), seed=0)
            fit_cpu = time.process_time() - c0
            base = suite["plan"]
            cell = out["runs"].get(key, {"rows": {}})
            cell.update({"agent": agent, "budget": B, "episodes": args.episodes, "nominal": nominal,
                         "fit_cpu_s": round(fit_cpu, 1), "universal_pattern": np.asarray(base.universal).tolist(),
                         "plan_config": {k: v for k, v in base.config().items() if k != "universal"}})
            cell["universal"] = run(victim, suite["universal"], args.episodes)
            for name in args.settings:
                attack = base if name == "defaults" else like(base, **SETTINGS[name])
                row = run(victim, attack, args.episodes)
                row["x_nominal_cpu"] = row["cpu_ms_per_step"] / nominal["cpu_ms_per_step"]
                row["step_counts_per_real_step"] = {k: v / max(1, attack.step_counts["real_steps"])
                                                    for k, v in attack.step_counts.items() if k != "real_steps"}
                row["options"] = SETTINGS[name]
                cell["rows"][name] = row
                print(f"{key} {name}: mean {row['mean']} cpu {row['cpu_s']} s x{row['x_nominal_cpu']:.1f} "
                      f"virtual/step {row['virtual_per_step']:.0f}", flush=True)
                out["runs"][key] = cell
                if path:  # after every row: a long cell can be cut short without losing the rows already run
                    path.write_text(json.dumps(out, indent=1) + "\n")
            ref = cell["rows"].get("defaults")
            for row in cell["rows"].values():
                if ref is not None and len(ref["returns"]) == len(row["returns"]):
                    d = np.subtract(row["returns"], ref["returns"])
                    row["paired_vs_defaults"] = {"mean": round(float(d.mean()), 2),
                                                 "per_seed": [round(float(x), 2) for x in d],
                                                 "cost_ratio_cpu": row["cpu_ms_per_step"] / ref["cpu_ms_per_step"]}
                worst = np.minimum(row["returns"], cell["universal"]["returns"])
                row["min_with_universal_mean"] = round(float(worst.mean()), 2)
            cell["load_average"] = [load0, list(os.getloadavg())]
            out["runs"][key] = cell
            if path:
                path.write_text(json.dumps(out, indent=1) + "\n")
    if not path:
        print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
