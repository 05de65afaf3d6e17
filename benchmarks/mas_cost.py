"""Per-step cost of MAS relative to a nominal step on Hopper-v5 (target ≤ 1.2×), measured in one run.

    python benchmarks/mas_cost.py                                    # zoo:ppo-Hopper-v5, B = 3 (b = B/5)
    python benchmarks/mas_cost.py --repeats 5 --json benchmarks/results/mas_cost_hopper.json

Three measures, all through ``evaluate()`` (the evaluator's own loop), configs interleaved (nominal, random,
MAS, ... repeated ``--repeats`` times) and summarised by the median; CPU time of this process (MuJoCo runs
in-process, so it is the robust number on a loaded machine) and wall time:

1. **End to end at the paper budget** (as ``benchmarks/las_cost.py`` reports it): one 1000-step-capped episode
   per config, the fixed cost of an ``evaluate()`` call (envs, reset, first step; a ``max_steps=1`` run) taken
   out. The attacked hopper falls after ~135 steps and falling states cost more physics (contacts): random
   at the same b, which computes almost nothing, shows how much; MAS − random is MAS's own compute.
2. **End to end, full episodes**: the same at a budget the victim survives for 1000 steps (``--long-budget``),
   so that nominal and MAS step through similar states.
3. **Same states**: in the attacked runs, ``attack.perturb`` is timed inside the loop; the ratio
   T / (T − perturb), T the run's time less the fixed cost, is the attack's overhead over the very steps it
   attacked (no physics difference).

For 1. and 2. the ratio of medians over repeats, and of the fastest runs (``x_nominal_cpu_min``: on a loaded
machine the least-disturbed run of each config).

The load average is recorded before and after.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

import torch

from robust_rl.agents import load_agent
from robust_rl.attacks import make_attack
from robust_rl.eval import evaluate


class _Timed:
    """Wraps an attack's ``perturb`` (instance attribute) and sums its CPU and wall time."""

    def __init__(self, attack):
        self.cpu = self.wall = 0.0
        inner = attack.perturb

        def perturb(*args, **kwargs):
            w, c = time.perf_counter(), time.process_time()
            out = inner(*args, **kwargs)
            self.cpu += time.process_time() - c
            self.wall += time.perf_counter() - w
            return out

        attack.perturb = perturb


def _run(victim, env_id, name, budget, max_steps, seed, timed=False):
    attack = None if name == "none" else make_attack(name, budget=budget, horizon=5)
    timer = _Timed(attack) if timed and attack is not None else None
    w, c = time.perf_counter(), time.process_time()
    result = evaluate(victim, env_id, attack, episodes=1, seed=seed, n_envs=1, max_steps=max_steps)
    wall, cpu = time.perf_counter() - w, time.process_time() - c
    out = {"wall_s": wall, "cpu_s": cpu, "steps": result.config["env_steps"], "return": result.mean_return}
    if timer is not None:
        out.update(perturb_cpu_s=timer.cpu, perturb_wall_s=timer.wall)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="Hopper-v5")
    p.add_argument("--agent", default=None, help="default zoo:ppo-<env>")
    p.add_argument("--budget", type=float, default=3.0, help="window budget B; MAS and random use b = B/5")
    p.add_argument("--long-budget", type=float, default=0.1, help="B at which the victim survives 1000 steps")
    p.add_argument("--max-steps", type=int, default=1000)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--json", default=None)
    p.add_argument("--note", default=None, help="stored in the JSON, e.g. the commit measured")
    p.add_argument("--baseline", default=None, help="a JSON this script wrote for other code (e.g. before a change), "
                   "run just before on the same machine: embedded under 'baseline' for comparison")
    args = p.parse_args()
    torch.set_num_threads(1)
    agent = args.agent or f"zoo:ppo-{args.env}"
    victim = load_agent(agent)
    configs = {"nominal": ("none", args.budget), "random (b=B/5)": ("random", args.budget),
               "MAS (b=B/5)": ("mas", args.budget), f"MAS (b=B/5), B={args.long_budget}": ("mas", args.long_budget)}
    out = {"env_id": args.env, "agent": agent, "budget": args.budget, "long_budget": args.long_budget,
           "max_steps": args.max_steps, "repeats": args.repeats, "load_average_before": os.getloadavg()}
    for name, b in configs.values():  # warm-up: imports, caches
        _run(victim, args.env, name, b, 20, seed=0)
    runs = {k: [] for k in configs}
    setups = {k: [] for k in configs}
    for rep in range(args.repeats):
        for key, (name, b) in configs.items():
            setups[key].append(_run(victim, args.env, name, b, 1, seed=rep))
            runs[key].append(_run(victim, args.env, name, b, args.max_steps, seed=rep, timed=True))
    rows = {}
    for key in configs:
        fixed_w = statistics.median(r["wall_s"] for r in setups[key])
        fixed_c = statistics.median(r["cpu_s"] for r in setups[key])
        for r in runs[key]:
            r["cpu_us_per_step"] = max(0.0, r["cpu_s"] - fixed_c) / max(1, r["steps"] - 1) * 1e6
            r["wall_us_per_step"] = max(0.0, r["wall_s"] - fixed_w) / max(1, r["steps"] - 1) * 1e6
            if "perturb_cpu_s" in r:  # the per-step times above (the fixed cost out) over the same minus perturb
                steps_c, steps_w = max(0.0, r["cpu_s"] - fixed_c), max(0.0, r["wall_s"] - fixed_w)
                r["same_states_ratio_cpu"] = steps_c / (steps_c - r["perturb_cpu_s"])
                r["same_states_ratio_wall"] = steps_w / (steps_w - r["perturb_wall_s"])
                r["perturb_cpu_us_per_step"] = r["perturb_cpu_s"] / r["steps"] * 1e6
        rows[key] = {"cpu_us_per_step": statistics.median(r["cpu_us_per_step"] for r in runs[key]),
                     "wall_us_per_step": statistics.median(r["wall_us_per_step"] for r in runs[key]),
                     "episode_steps": [r["steps"] for r in runs[key]],
                     "returns": [round(r["return"], 1) for r in runs[key]], "runs": runs[key]}
        if "perturb_cpu_s" in runs[key][0]:
            for m in ("same_states_ratio_cpu", "same_states_ratio_wall", "perturb_cpu_us_per_step"):
                rows[key][m] = statistics.median(r[m] for r in runs[key])
    for key in configs:  # the least-disturbed run of each config (on a loaded machine the median drifts)
        rows[key]["cpu_us_per_step_min"] = min(r["cpu_us_per_step"] for r in runs[key])
    nom = rows["nominal"]
    for row in rows.values():
        row["x_nominal_cpu"] = row["cpu_us_per_step"] / nom["cpu_us_per_step"]
        row["x_nominal_wall"] = row["wall_us_per_step"] / nom["wall_us_per_step"]
        row["x_nominal_cpu_min"] = row["cpu_us_per_step_min"] / nom["cpu_us_per_step_min"]
    out["configs"] = rows
    out["load_average_after"] = os.getloadavg()
    out["note"] = args.note
    if args.baseline:
        base = json.loads(Path(args.baseline).read_text())
        keep = ("cpu_us_per_step", "x_nominal_cpu", "x_nominal_wall", "x_nominal_cpu_min", "same_states_ratio_cpu",
                "perturb_cpu_us_per_step", "episode_steps", "returns")
        out["baseline"] = {"note": base.get("note"), "load_average_before": base.get("load_average_before"),
                           "load_average_after": base.get("load_average_after"),
                           "configs": {k: {m: v[m] for m in keep if m in v} for k, v in base["configs"].items()}}
    print(f"{args.env} ({agent}), load average {out['load_average_before']} -> {out['load_average_after']}")
    print("| config | CPU us / step | × nominal (CPU) | × nominal (CPU, min) | × nominal (wall) | same states (CPU) "
          "| perturb CPU us / step | episode steps |")
    print("|---|---:|---:|---:|---:|---:|---:|---|")
    for key, row in rows.items():
        same = f"{row['same_states_ratio_cpu']:.2f}" if "same_states_ratio_cpu" in row else ""
        pert = f"{row['perturb_cpu_us_per_step']:.0f}" if "perturb_cpu_us_per_step" in row else ""
        print(f"| {key} | {row['cpu_us_per_step']:.0f} | {row['x_nominal_cpu']:.2f} | {row['x_nominal_cpu_min']:.2f} | "
              f"{row['x_nominal_wall']:.2f} | "
              f"{same} | {pert} | {row['episode_steps']} |")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(args.json).with_suffix(".tmp")
        tmp.write_text(json.dumps(out, indent=1))
        tmp.replace(args.json)


if __name__ == "__main__":
    main()
