"""Planning attack: cost per real step relative to a nominal step, and strength against LAS on the same seeds.

Cost: nominal, LAS and plan (default options, and any ``--plan`` variants) are timed interleaved in one run
(config A, B, C, A, B, C, ...), medians over ``--repeats``; the fixed cost of an evaluate() call (env
construction, reset, first step; measured with max_steps=1) is taken out before dividing by the step count,
as in las_cost.py. "plan (defaults, reference path)" is the same attack with the rollouts stepped through
gymnasium's ``step`` and the victim's ``act_and_params`` (what the planner did before ``mujoco_batch``): the
same results, so the ratio of the two is the speedup, measured in the same run. A last run of plan (defaults)
splits its CPU time per real step into ``mj_step`` (all of it: the physics floor), the rollout policy, the LAS
candidate (less its mj_step) and the rest. Strength: LAS and plan on the same episode seeds (full episodes),
per-seed returns and the paired difference. Both report the load average (2 shared cores). Usage:

    python benchmarks/plan_cost.py --cost --env Hopper-v5 --budget 0.5 --json benchmarks/results/plan_cost.json
    python benchmarks/plan_cost.py --strength --env Hopper-v5 --budget 0.5 --episodes 5 \\
        --json benchmarks/results/plan_strength_hopper.json
    python benchmarks/plan_cost.py --strength --env LunarLanderContinuous-v3 --budget 2 --episodes 5
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

import numpy as np
import torch

import robust_rl.attacks.plan as plan
import robust_rl.envs.rollout as rollout
from robust_rl.agents import load_agent
from robust_rl.attacks import make_attack
from robust_rl.attacks.las import LAS
from robust_rl.attacks.universal import UniversalAttack
from robust_rl.eval import evaluate

_NUMPY_MEAN = plan._numpy_mean


def _attack(name, B, H, opts):
    return None if name == "none" else make_attack(name, budget=B, horizon=H, **opts)


def _timed(victim, env_id, name, B, H, opts, max_steps, seed):
    opts = dict(opts)
    reference = opts.pop("reference", False)
    attack = _attack(name, B, H, opts)
    rollout.FAST_MUJOCO = not reference
    plan._numpy_mean = (lambda victim: None) if reference else _NUMPY_MEAN
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        result = evaluate(victim, env_id, attack, episodes=1, seed=seed, n_envs=1, max_steps=max_steps)
    finally:
        rollout.FAST_MUJOCO, plan._numpy_mean = True, _NUMPY_MEAN
    return {"wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0,
            "steps": result.config["env_steps"], "virtual": result.config["virtual_steps"],
            "return": result.mean_return}


def _parse_plan(text: str) -> dict:
    """'candidates=16,iterations=3,tail=10' -> options."""
    out = {}
    for part in filter(None, text.split(",")):
        key, value = part.split("=", 1)
        out[key.strip()] = int(value) if value.strip().lstrip("-").isdigit() else float(value)
    return out


def cost(args, victim) -> dict:
    configs = {"nominal": ("none", {}), "LAS": ("las", {}), "plan (defaults)": ("plan", {}),
               "plan (defaults, reference path)": ("plan", {"reference": True})}
    for text in args.plan:
        configs[f"plan ({text})"] = ("plan", _parse_plan(text))
    for name, opts in configs.values():  # warm-up
        _timed(victim, args.env, name, args.budget, args.horizon, opts, 5, 0)
    runs = {k: [] for k in configs}
    setups = {k: [] for k in configs}
    for rep in range(args.repeats):
        for key, (name, opts) in configs.items():
            setups[key].append(_timed(victim, args.env, name, args.budget, args.horizon, opts, 1, rep))
            runs[key].append(_timed(victim, args.env, name, args.budget, args.horizon, opts, args.max_steps, rep))
    rows = {}
    for key in configs:
        fw = statistics.median(r["wall_s"] for r in setups[key])
        fc = statistics.median(r["cpu_s"] for r in setups[key])
        wall = [max(0.0, r["wall_s"] - fw) / max(1, r["steps"] - 1) for r in runs[key]]
        cpu = [max(0.0, r["cpu_s"] - fc) / max(1, r["steps"] - 1) for r in runs[key]]
        rows[key] = {"ms_per_step": statistics.median(wall) * 1e3, "cpu_ms_per_step": statistics.median(cpu) * 1e3,
                     "virtual_steps_per_step": statistics.median(r["virtual"] / r["steps"] for r in runs[key]),
                     "episode_steps": [r["steps"] for r in runs[key]],
                     "returns": [round(r["return"], 1) for r in runs[key]], "options": configs[key][1]}
    for row in rows.values():
        row["x_nominal"] = row["ms_per_step"] / rows["nominal"]["ms_per_step"]
        row["x_nominal_cpu"] = row["cpu_ms_per_step"] / rows["nominal"]["cpu_ms_per_step"]
    out = {"configs": rows, "load_average": list(os.getloadavg())}
    ref = rows["plan (defaults, reference path)"]
    out["speedup_cpu_vs_reference_path"] = ref["cpu_ms_per_step"] / rows["plan (defaults)"]["cpu_ms_per_step"]
    out["identical_returns_vs_reference_path"] = ref["returns"] == rows["plan (defaults)"]["returns"]
    out["breakdown"] = breakdown(args, victim, rows["nominal"]["cpu_ms_per_step"])
    return out


def breakdown(args, victim, nominal_cpu_ms) -> dict:
    """CPU ms per real step of plan (defaults) spent in mj_step, the rollout policy and the LAS candidate
    (timers around each call: a few percent of overhead of their own)."""
    import mujoco

    spent = {"mj_step": 0.0, "rollout policy": 0.0, "LAS candidate": 0.0}

    def timer(fn, key):
        def wrapped(*a, **k):
            c, inner = time.process_time(), spent["mj_step"]
            try:
                return fn(*a, **k)
            finally:  # exclusive: the mj_step calls inside are counted once, as mj_step
                spent[key] += time.process_time() - c - (spent["mj_step"] - inner if key != "mj_step" else 0.0)
        return wrapped

    saved = mujoco.mj_step, plan._Policy.__call__, LAS._perturb
    mujoco.mj_step = timer(saved[0], "mj_step")
    plan._Policy.__call__ = timer(saved[1], "rollout policy")
    LAS._perturb = timer(saved[2], "LAS candidate")
    try:
        c0 = time.process_time()
        result = evaluate(victim, args.env, _attack("plan", args.budget, args.horizon, {}), episodes=1, seed=0,
                          n_envs=1, max_steps=args.max_steps)
        total = time.process_time() - c0
    finally:
        mujoco.mj_step, plan._Policy.__call__, LAS._perturb = saved
    n = result.config["env_steps"]
    ms = {k: 1e3 * v / n for k, v in spent.items()}
    ms["rest"] = 1e3 * total / n - sum(ms.values())
    return {"cpu_ms_per_step": ms, "x_nominal_cpu": {k: v / nominal_cpu_ms for k, v in ms.items()},
            "virtual_steps_per_step": result.config["virtual_steps"] / n, "steps": n}


def strength(args, victim) -> dict:
    out = {}
    configs = {"las": ("las", {}), "plan": ("plan", {})}
    for text in args.plan:
        configs[f"plan ({text})"] = ("plan", _parse_plan(text))
    if args.universal:  # a fitted universal pattern: the universal attack itself, and plan seeded with it
        unit = [[float(x) for x in row.split(",")] for row in args.universal.split(";")]
        configs["universal"] = ("universal", {"pattern": unit})
        pattern = UniversalAttack(budget=args.budget, horizon=args.horizon, pattern=unit).pattern
        configs["plan (universal-seeded)"] = ("plan", {"universal": pattern})
    for key, (name, opts) in configs.items():
        if key in args.skip:
            continue
        t0 = time.perf_counter()
        result = evaluate(victim, args.env, _attack(name, args.budget, args.horizon, opts), episodes=args.episodes,
                          seed=args.seed, n_envs=1)
        out[key] = {"returns": [round(r["return"], 1) for r in result.records],
                    "lengths": [r["length"] for r in result.records], "mean": result.mean_return,
                    "max_window_norm": max(r["max_window_norm"] for r in result.records),
                    "wall_s": round(time.perf_counter() - t0, 1),
                    "options": {k: np.asarray(v).tolist() for k, v in opts.items()}}
        print(key, out[key], flush=True)
    las = np.array(out["las"]["returns"]) if "las" in out else None
    for key in out:
        if key != "las" and las is not None:
            diff = np.array(out[key]["returns"]) - las
            out[key]["paired_diff_vs_las"] = {"mean": float(diff.mean()), "wins": int((diff < 0).sum()),
                                              "episodes": len(diff)}
    return {"attacks": out, "load_average": list(os.getloadavg()), "episodes": args.episodes, "seed": args.seed}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="Hopper-v5")
    parser.add_argument("--agent", default=None, help="default zoo:ppo-ENV")
    parser.add_argument("--budget", type=float, default=0.5)
    parser.add_argument("--horizon", type=int, default=5)
    parser.add_argument("--cost", action="store_true")
    parser.add_argument("--strength", action="store_true")
    parser.add_argument("--plan", action="append", default=[], metavar="K=V,...",
                        help="an extra plan variant, e.g. candidates=16,iterations=3,tail=10 (repeatable)")
    parser.add_argument("--universal", default=None, metavar="U",
                        help="strength: a universal pattern 'u1,u2;...' (unit, as UniversalAttack takes it, e.g. "
                        "from a fitted cell's config): also run universal and plan seeded with it")
    parser.add_argument("--skip", action="append", default=[], help="strength: skip this config (e.g. plan)")
    parser.add_argument("--max-steps", type=int, default=100, help="cost: steps per timed episode")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    torch.set_num_threads(1)
    agent = args.agent or f"zoo:ppo-{args.env}"
    victim = load_agent(agent)
    report = {"env_id": args.env, "agent": agent, "budget": args.budget, "horizon": args.horizon,
              "spatial": "l2", "temporal": "l2", "deterministic": True,
              "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS")}
    if args.cost:
        report["cost"] = cost(args, victim)
        load = ", ".join(f"{x:.1f}" for x in report["cost"]["load_average"])
        print(f"\n## {args.env} plan cost, B = {args.budget}, H = {args.horizon} (load average {load}, 2 cores)")
        print("| config | wall ms / step | × nominal | CPU ms / step | × nominal (CPU) | virtual steps / step |")
        print("|---|---:|---:|---:|---:|---:|")
        for key, row in report["cost"]["configs"].items():
            print(f"| {key} | {row['ms_per_step']:.2f} | {row['x_nominal']:.1f} | {row['cpu_ms_per_step']:.2f} | "
                  f"{row['x_nominal_cpu']:.1f} | {row['virtual_steps_per_step']:.0f} |")
        split = report["cost"]["breakdown"]
        print(f"\nspeedup vs the reference path (CPU): {report['cost']['speedup_cpu_vs_reference_path']:.2f}x; "
              f"same returns: {report['cost']['identical_returns_vs_reference_path']}")
        print("plan (defaults) CPU per real step: " + ", ".join(
            f"{k} {v:.2f} ms ({split['x_nominal_cpu'][k]:.1f}x nominal)" for k, v in split["cpu_ms_per_step"].items()))
    if args.strength:
        report["strength"] = strength(args, victim)
    if args.json:
        path = Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(report, indent=1))
        tmp.replace(path)


if __name__ == "__main__":
    main()
