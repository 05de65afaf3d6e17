"""Cost of the attacks relative to a nominal step, and of exact snapshots relative to replay-from-reset.

Everything is measured in one run, interleaved (config A, B, C, A, B, C, ...) and summarised by the median,
so that the ratios are meaningful on a shared, noisy machine. Usage:

    python benchmarks/las_cost.py                      # Hopper-v5 and LunarLanderContinuous-v3, zoo PPO agents
    python benchmarks/las_cost.py --envs Hopper-v5 --max-steps 1000 --repeats 3 --json benchmarks/results/las_cost.json

The fixed cost of each evaluate() call (env construction, reset, first step; measured with max_steps=1)
is subtracted before dividing by the step count. Wall time and this process's CPU time are both reported:
on a loaded machine CPU time is the robust one for in-process simulators (MuJoCo); for Box2D the env
servers' CPU time is not in it. Reported per env: time per real env step for nominal, MAS (b = B/H), LAS
(H = 5, 10) with the exact snapshot method, and LAS (H = 5) with replay-from-reset snapshots (the authors'
approach); nominal, MAS and LAS with 8 episodes run as one vectorised batch (as sweeps run them; ratios to
the batched nominal run); on Hopper, LAS at a budget the agent survives for 1000 steps, exact vs replay;
the LAS floor (1 + virtual steps per real step); and the cost of one restore at t = 100/500/1000 by
snapshot vs replay. On hybrid (Box2D) envs also LAS with fork snapshots only, its look-ahead run inside the env
server (one request per real step) and, for comparison in the same run, a round trip per virtual step; and LAS
with the look-ahead "as before" (``robust_rl.envs.virtual.SERVED_LOOKAHEAD = False``: in-process replay forks
while the episode is young, a request with a fresh fork per look-ahead once it lives in a server), single and
batched, against the current path (the real step brings the look-ahead from a spare copy in the env server
where that is cheaper); and LAS with its warm start (each window's gradient search starts from the last plan's
δ), with all its steps and with 5. The returns of each pair of paths must be equal: the paths change no number.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from robust_rl.agents import load_agent
from robust_rl.agents.zoo import zoo_names
from robust_rl.attacks import make_attack
from robust_rl.envs import capture, make_env, restore
from robust_rl.envs.virtual import EnvListSims
from robust_rl.eval import evaluate

BUDGETS = {"Hopper-v5": 3.0, "LunarLanderContinuous-v3": 4.0}
# A budget small enough that the zoo agent survives the full 1000 steps under LAS H=5 (Hopper: the return
# stays at ~3490 of 3510), so that the exact-vs-replay comparison also covers a full-length episode: at the
# paper's budget the attacked hopper falls after ~130 steps and replay never gets far from reset.
LONG_BUDGETS = {"Hopper-v5": 0.1}
# LAS variants timed beside the defaults: the attack name of a config, and its options
VARIANTS = {"las-warm": ("las", {"warm_start": True}), "las-warm5": ("las", {"warm_start": True, "warm_steps": 5})}


def _victim(env_id: str, override: dict[str, str]):
    if env_id in override:
        return load_agent(override[env_id]), override[env_id]
    name = f"ppo-{env_id}"
    if name in zoo_names():
        return load_agent(f"zoo:{name}"), f"zoo:{name}"
    import gymnasium as gym
    from stable_baselines3 import PPO

    model = PPO("MlpPolicy", gym.make(env_id), policy_kwargs={"net_arch": [256, 256]}, seed=0, device="cpu")
    path = Path("/tmp") / f"untrained-ppo-{env_id}.zip"
    model.save(path)
    return load_agent(path), "untrained PPO [256, 256] (no zoo agent found)"


def _time_config(victim, env_id, attack_name, B, H, max_steps, snapshot, seed, n_envs=1):
    import robust_rl.envs.virtual as virtual

    attack_name, options = VARIANTS.get(attack_name, (attack_name, {}))
    attack = None if attack_name == "none" else make_attack(attack_name, budget=B, horizon=H, **options)
    served = snapshot != "fork-rt"  # "fork-rt": fork snapshots, LAS's look-ahead a round trip per virtual step
    before = snapshot.endswith("-before")  # the look-ahead as before (see the module docstring)
    snapshot = snapshot.removesuffix("-before")
    saved = EnvListSims.nominal_rollouts
    if not served:
        del EnvListSims.nominal_rollouts
    virtual.SERVED_LOOKAHEAD = not before
    try:
        t0, c0 = time.perf_counter(), time.process_time()
        result = evaluate(victim, env_id, attack, episodes=n_envs, seed=seed, n_envs=n_envs, max_steps=max_steps,
                          snapshot="fork" if snapshot == "fork-rt" else snapshot)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    finally:
        EnvListSims.nominal_rollouts = saved
        virtual.SERVED_LOOKAHEAD = True
    steps = result.config["env_steps"]
    return {"s_per_step": wall / steps, "cpu_per_step": cpu / steps, "steps": steps,
            "virtual_per_step": result.config["virtual_steps"] / steps, "return": result.mean_return,
            "wall_s": wall, "cpu_s": cpu}


def snapshot_method_of(env_id: str) -> str:
    from robust_rl.envs import snapshot_method

    env = make_env(env_id)
    try:
        return snapshot_method(env)
    finally:
        env.close()


def _restore_cost(env_id: str, snapshot: str, t: int, reps: int) -> float:
    """Seconds per restore of a state reached after t steps (the same seeded random actions for both
    methods; the episode is not reset when it ends, so replay always re-applies exactly t actions)."""
    import warnings

    env = make_env(env_id, snapshot=snapshot)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for _ in range(t):
            env.step(rng.uniform(env.action_space.low, env.action_space.high).astype(env.action_space.dtype))
        snap = capture(env)
        t0 = time.perf_counter()
        for _ in range(reps):
            restore(env, snap)
        cost = (time.perf_counter() - t0) / reps
    env.close()
    return cost


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", nargs="+", default=["Hopper-v5", "LunarLanderContinuous-v3"])
    parser.add_argument("--max-steps", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", default=None)
    parser.add_argument("--no-long", action="store_true", help="skip the full-episode exact-vs-replay pair")
    parser.add_argument("--batch", type=int, default=8, help="also time N episodes run as one batch (1: skip)")
    parser.add_argument("--agent", action="append", default=[], metavar="ENV=PATH",
                        help="use this model for ENV instead of zoo:ppo-ENV (repeatable)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    report = {}
    for env_id in args.envs:
        load_start = list(__import__("os").getloadavg())
        victim, agent = _victim(env_id, dict(a.split("=", 1) for a in args.agent))
        B = BUDGETS.get(env_id, 3.0)
        # Random spends the same b per step at almost no compute: its episodes end as early as MAS's, so the
        # gap between the two is MAS's own cost, and random's ratio is what the falling states' physics costs.
        configs = {"nominal": ("none", B, 5, "auto"), "random (b=B/5)": ("random", B, 5, "auto"),
                   "MAS (b=B/5)": ("mas", B, 5, "auto"),
                   "LAS H=5": ("las", B, 5, "auto"), "LAS H=10": ("las", B, 10, "auto"),
                   "LAS H=5, replay snapshots": ("las", B, 5, "replay"),
                   # the warm start (each window's search starts from the last plan's delta), all 25 steps or 5
                   "LAS H=5, warm start": ("las-warm", B, 5, "auto"),
                   "LAS H=5, warm start, 5 warm steps": ("las-warm5", B, 5, "auto")}
        if snapshot_method_of(env_id) == "hybrid":  # the two methods the hybrid combines, on their own
            configs["LAS H=5, look-ahead as before"] = ("las", B, 5, "auto-before")
            configs["LAS H=5, fork snapshots only"] = ("las", B, 5, "fork")  # look-ahead inside the server
            configs["LAS H=5, fork snapshots only, look-ahead as before"] = ("las", B, 5, "fork-before")
            configs["LAS H=5, fork snapshots, a round trip per virtual step"] = ("las", B, 5, "fork-rt")
        if args.batch > 1:  # episodes run as one vectorised batch, as sweeps run them: per-step overhead shared
            configs.update({f"nominal, {args.batch} envs batched": ("none", B, 5, "auto", args.batch),
                            f"MAS (b=B/5), {args.batch} envs batched": ("mas", B, 5, "auto", args.batch),
                            f"LAS H=5, {args.batch} envs batched": ("las", B, 5, "auto", args.batch)})
            if snapshot_method_of(env_id) == "hybrid":
                configs[f"LAS H=5, {args.batch} envs batched, look-ahead as before"] = ("las", B, 5, "auto-before",
                                                                                        args.batch)
        long_b = LONG_BUDGETS.get(env_id) if not args.no_long else None
        if long_b is not None:
            configs[f"LAS H=5 B={long_b} (full episode)"] = ("las", long_b, 5, "auto")
            configs[f"LAS H=5 B={long_b} (full episode), replay snapshots"] = ("las", long_b, 5, "replay")
        runs = {k: [] for k in configs}
        setups = {k: [] for k in configs}
        for name, b, h, snap, *batch in configs.values():  # warm-up: imports, caches, env spares
            _time_config(victim, env_id, name, b, h, 10, snap, seed=0, n_envs=batch[0] if batch else 1)
        for rep in range(args.repeats):
            for key, (name, b, h, snap, *batch) in configs.items():
                n = batch[0] if batch else 1
                # The fixed cost of an evaluate() call (building the envs, reset, the first step) is measured
                # with max_steps=1 and taken out, so that short attacked episodes are not charged more of it
                # per step than 1000-step nominal ones.
                setups[key].append(_time_config(victim, env_id, name, b, h, 1, snap, seed=rep, n_envs=n))
                if snap == "replay" and rep > 0:
                    continue  # O(T^2): once is enough (and it dominates the run time)
                runs[key].append(_time_config(victim, env_id, name, b, h, args.max_steps, snap, seed=rep, n_envs=n))
        for key in configs:
            fixed_w = statistics.median(r["wall_s"] for r in setups[key])
            fixed_c = statistics.median(r["cpu_s"] for r in setups[key])
            fixed_n = statistics.median(r["steps"] for r in setups[key])
            for r in runs[key]:
                r["s_per_step"] = max(0.0, r["wall_s"] - fixed_w) / max(1, r["steps"] - fixed_n)
                r["cpu_per_step"] = max(0.0, r["cpu_s"] - fixed_c) / max(1, r["steps"] - fixed_n)
                r["setup_ms"] = fixed_w * 1e3
        med = {k: statistics.median(r["s_per_step"] for r in v) for k, v in runs.items()}
        cpu = {k: statistics.median(r["cpu_per_step"] for r in v) for k, v in runs.items()}
        def base(k):  # batched configs are compared with the batched nominal run
            return f"nominal, {args.batch} envs batched" if "batched" in k else "nominal"

        rows = {k: {"ms_per_step": med[k] * 1e3, "x_nominal": med[k] / med[base(k)],
                    "cpu_ms_per_step": cpu[k] * 1e3, "x_nominal_cpu": cpu[k] / cpu[base(k)],
                    "virtual_steps_per_step": statistics.median(r["virtual_per_step"] for r in runs[k]),
                    "episode_steps": [r["steps"] for r in runs[k]],
                    "setup_ms": runs[k][0]["setup_ms"],
                    "returns": [round(r["return"], 1) for r in runs[k]]} for k in runs}
        method = snapshot_method_of(env_id)
        restores = {t: {"snapshot_ms": _restore_cost(env_id, "auto", t, 50) * 1e3,
                        "replay_ms": _restore_cost(env_id, "replay", t, 3) * 1e3} for t in (100, 500, 1000)}
        report[env_id] = {"agent": agent, "budget": B, "snapshot_method": method, "attacks": rows,
                          "replay_vs_exact_LAS": med["LAS H=5, replay snapshots"] / med["LAS H=5"],
                          "replay_vs_exact_LAS_cpu": cpu["LAS H=5, replay snapshots"] / cpu["LAS H=5"],
                          **({"LAS_vs_before": med["LAS H=5"] / med["LAS H=5, look-ahead as before"]}
                             if "LAS H=5, look-ahead as before" in med else {}),
                          "load_average_start": load_start,
                          "load_average": list(__import__("os").getloadavg()),
                          **_long_ratios(long_b, med, cpu),
                          "restore": restores}
        _print(env_id, report[env_id])
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(report, indent=1))


def _long_ratios(long_b, med, cpu) -> dict:
    if long_b is None:
        return {}
    exact, replay = f"LAS H=5 B={long_b} (full episode)", f"LAS H=5 B={long_b} (full episode), replay snapshots"
    return {"long_budget": long_b, "replay_vs_exact_LAS_long": med[replay] / med[exact],
            "replay_vs_exact_LAS_long_cpu": cpu[replay] / cpu[exact]}


def _print(env_id: str, rep: dict) -> None:
    print(f"\n## {env_id} — {rep['agent']}, B = {rep['budget']}, snapshots: {rep['snapshot_method']}\n")
    print(f"load average at the end: {', '.join(f'{x:.1f}' for x in rep['load_average'])} (2 cores)\n")
    print("| config | wall ms / real step | × nominal (wall) | CPU ms / real step | × nominal (CPU) "
          "| virtual steps / real step | episode steps |")
    print("|---|---:|---:|---:|---:|---:|---|")
    for key, row in rep["attacks"].items():
        print(f"| {key} | {row['ms_per_step']:.2f} | {row['x_nominal']:.2f} | {row['cpu_ms_per_step']:.2f} | "
              f"{row['x_nominal_cpu']:.2f} | {row['virtual_steps_per_step']:.2f} | {row['episode_steps']} |")
    print(f"\nLAS H=5 with replay snapshots costs {rep['replay_vs_exact_LAS']:.1f}× (wall) / "
          f"{rep['replay_vs_exact_LAS_cpu']:.1f}× (CPU) LAS H=5 with exact snapshots, on the same episode.")
    if "long_budget" in rep:
        print(f"On a full-length episode (B = {rep['long_budget']}): replay costs "
              f"{rep['replay_vs_exact_LAS_long']:.1f}× (wall) / "
              f"{rep['replay_vs_exact_LAS_long_cpu']:.1f}× (CPU) exact snapshots.")
    print()
    print("| restore at step t | exact snapshot (ms) | replay from reset (ms) | ratio |")
    print("|---:|---:|---:|---:|")
    for t, row in rep["restore"].items():
        print(f"| {t} | {row['snapshot_ms']:.3f} | {row['replay_ms']:.2f} | "
              f"{row['replay_ms'] / row['snapshot_ms']:.0f}× |")


if __name__ == "__main__":
    main()
