"""Cost of one full (non-quick) leaderboard entry for Hopper, against the 30-minute target on this machine.

A full entry is 50 clean episodes, and at each of the track's budgets (5 for Hopper) the whole suite (random,
MAS, LAS, universal with its CEM fit, learned) on 20 seeds, plus the learned adversary's training
(``ADVERSARY_TIMESTEPS``). Running all of it takes long on a shared machine, so this runs the *same cells*
(same code path: safe loader, resource-limited child, full non-quick settings) scaled down, and extrapolates
with the cost structure each cell reports:

- adversary: trained for ``--adv-timesteps`` (2 PPO rollouts); the card's training curve gives the wall time
  at each rollout, so fixed cost (the constant-δ init search, env setup) = t(rollout 1) − slope and the
  per-rollout slope = t(rollout 2) − t(rollout 1); full = fixed + slope × ceil(timesteps / rollout size);
- clean: ``--clean-episodes`` episodes, scaled linearly to 50;
- budget cells at the smallest and the largest budget with ``--episodes`` seeds each: the suite build (the
  universal fit, independent of the seed count) once, plus every attack's evaluation wall time scaled to 20
  seeds; the budgets in between are charged the mean of the two measured ones.

Usage (writes the result of record with the load average):

    python benchmarks/leaderboard_cost.py [--episodes 2] [--clean-episodes 5] \
        [--json benchmarks/results/leaderboard_cost_hopper.json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import tempfile
import time
from pathlib import Path

from robust_rl.attacks.threat import load_threat
from robust_rl.leaderboard import protocol as P
from robust_rl.leaderboard.submit import plan_cells, run_protocol_cell

TARGET_S = 30 * 60


def makespan(cells: dict[str, float], workers: int) -> float:
    """Longest-processing-time schedule of the evaluation cells on ``workers`` (the adversary runs first, alone:
    every budget cell needs it)."""
    load = [0.0] * workers
    for t in sorted((t for k, t in cells.items() if k != "adversary"), reverse=True):
        load[load.index(min(load))] += t
    return cells.get("adversary", 0.0) + max(load)


def from_entry(path: str) -> dict:
    """The measured cost of a finished full entry: per-cell CPU seconds (each cell is one single-threaded child,
    so its CPU time is what it costs an idle core), their sum, and the 1- and 2-worker makespans."""
    e = json.loads(Path(path).read_text())
    if e["quick"]:
        raise SystemExit(f"{path} is a quick entry: the cost target is about full entries")
    cpu = {k: float(v) for k, v in e["cost"]["cell_cpu_s"].items()}
    out = {"entry": path, "env": e["env"], "protocol_version": e["protocol_version"], "commit": e.get("commit"),
           "cell_cpu_s": cpu, "cpu_s": round(sum(cpu.values()), 1),
           "idle_makespan_s": {str(w): round(makespan(cpu, w), 1) for w in (1, 2)},
           "run": {"workers": e["cost"]["workers"], "submit_wall_s": e["cost"]["submit_wall_s"],
                   "cell_wall_s": e["cost"]["cell_wall_s"]},
           "target_s": TARGET_S}
    out["meets_target_on_2_idle_cores"] = out["idle_makespan_s"]["2"] <= TARGET_S
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="robust_rl/agents/zoo/ppo-Hopper-v5/model.zip")
    ap.add_argument("--obs-norm", default="results/leaderboard-agents/zoo-stats/ppo-Hopper-v5.npz")
    ap.add_argument("--env", default="Hopper-v5")
    ap.add_argument("--episodes", type=int, default=2, help="attack seeds per measured budget cell")
    ap.add_argument("--clean-episodes", type=int, default=5)
    ap.add_argument("--adv-timesteps", type=int, default=8192, help="2 rollouts of 4 envs x 1024 steps")
    ap.add_argument("--json", default="benchmarks/results/leaderboard_cost_hopper.json")
    ap.add_argument("--from-entry", default=None, metavar="ENTRY.json",
                    help="report the measured cost of a finished full entry instead (no run); its JSON goes "
                         "under 'measured_entry' of --json")
    args = ap.parse_args()
    if args.from_entry:
        res = from_entry(args.from_entry)
        path = Path(args.json)
        data = json.loads(path.read_text()) if path.is_file() else {}
        data["measured_entry"] = res
        path.write_text(json.dumps(data, indent=1) + "\n")
        print(json.dumps(res, indent=1))
        return
    load_start = list(os.getloadavg())
    threat = load_threat(P.DEFAULT_THREAT)
    t_all = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="lb-cost-") as tmp:
        work = Path(tmp)
        adversary, cells = plan_cells(model=Path(args.model), env_id=args.env, algo="ppo", name="bench",
                                      obs_norm=Path(args.obs_norm), threat=threat, quick=False,
                                      adversary_dir=work / "adversary")
        full_timesteps = adversary["timesteps"]
        run_protocol_cell({**adversary, "timesteps": args.adv_timesteps}, str(work))
        card = json.loads((work / "adversary" / "card.json").read_text())
        curve = [row for row in card.get("curve", card.get("training_curve", [])) if "wall_s" in row]
        rollout = card["training"]["n_envs"] * card["training"]["ppo"]["n_steps"]
        if len(curve) >= 2:
            slope = curve[1]["wall_s"] - curve[0]["wall_s"]
            fixed = curve[0]["wall_s"] - slope
        else:  # no per-rollout times: charge the whole run per rollout (an over-estimate)
            slope, fixed = card["training"]["wall_s"] / max(1, args.adv_timesteps // rollout), 0.0
        adv_full = fixed + slope * math.ceil(full_timesteps / rollout)
        # CPU seconds of the child (single-threaded: what the wall time would be on an idle core)
        adv_cpu = json.loads((work / "cells" / "adversary.json").read_text())["result"]["cpu_s"]
        adv_cpu_full = adv_cpu * adv_full / max(card["training"]["wall_s"], 1e-9)

        clean = next(c for c in cells if c["kind"] == "clean")
        t0 = time.perf_counter()
        run_protocol_cell({**clean, "episodes": args.clean_episodes}, str(work))
        clean_measured = time.perf_counter() - t0
        clean_full = clean_measured * P.CLEAN_EPISODES / args.clean_episodes
        clean_cpu = json.loads((work / "cells" / "clean.json").read_text())["result"]["cpu_s"]
        clean_cpu_full = clean_cpu * P.CLEAN_EPISODES / args.clean_episodes

        budget_cells = [c for c in cells if c["kind"] == "budget"]
        measured = {}
        for c in (budget_cells[0], budget_cells[-1]):
            run_protocol_cell({**c, "episodes": args.episodes}, str(work))
            res = json.loads((work / "cells" / f"{c['cell']}.json").read_text())["result"]
            per_attack = {n: w * P.ATTACK_EPISODES / args.episodes for n, w in res["attack_wall_s"].items()}
            measured[c["budget"]] = {"suite_build_s": res["suite_wall_s"], "attack_eval_s_at_20": per_attack,
                                     "measured_cell_s": res["wall_s"],
                                     "full_cell_s": res["suite_wall_s"] + sum(per_attack.values()),
                                     "suite_cpu_s": res["suite_cpu_s"], "eval_cpu_s": res["cpu_s"] - res["suite_cpu_s"],
                                     "full_cell_cpu_s": res["suite_cpu_s"] + (res["cpu_s"] - res["suite_cpu_s"])
                                     * P.ATTACK_EPISODES / args.episodes}
    middle = len(budget_cells) - 2
    mean_cell = sum(m["full_cell_s"] for m in measured.values()) / len(measured)
    budgets_full = sum(m["full_cell_s"] for m in measured.values()) + middle * mean_cell
    total = adv_full + clean_full + budgets_full
    mean_cpu = sum(m["full_cell_cpu_s"] for m in measured.values()) / len(measured)
    budgets_cpu = sum(m["full_cell_cpu_s"] for m in measured.values()) + middle * mean_cpu
    total_cpu = adv_cpu_full + clean_cpu_full + budgets_cpu
    out = {
        "env": args.env, "model": args.model, "protocol_version": P.PROTOCOL_VERSION,
        "full_entry": {"clean_episodes": P.CLEAN_EPISODES, "attack_episodes": P.ATTACK_EPISODES,
                       "budgets": [c["budget"] for c in budget_cells], "suite": budget_cells[0]["attacks"],
                       "adversary_timesteps": full_timesteps},
        "measured": {"adversary": {"timesteps": args.adv_timesteps, "rollout_steps": rollout,
                                   "fixed_s": round(fixed, 1), "per_rollout_s": round(slope, 1)},
                     "clean": {"episodes": args.clean_episodes, "wall_s": round(clean_measured, 1)},
                     "budget_cells": {f"{b:g}": m for b, m in measured.items()}, "episodes": args.episodes},
        "estimate_s": {"adversary": round(adv_full, 1), "clean": round(clean_full, 1),
                       "budgets": round(budgets_full, 1), "total": round(total, 1)},
        "estimate_cpu_s": {"adversary": round(adv_cpu_full, 1), "clean": round(clean_cpu_full, 1),
                           "budgets": round(budgets_cpu, 1), "total": round(total_cpu, 1),
                           "note": "child CPU time: the wall time on an idle core (every cell is single-threaded)"},
        "target_s": TARGET_S, "ratio_to_target": round(total / TARGET_S, 2),
        "ratio_to_target_cpu": round(total_cpu / TARGET_S, 2),
        "benchmark_wall_s": round(time.perf_counter() - t_all, 1),
        "load_average_start": load_start, "load_average_end": list(os.getloadavg()), "cpus": os.cpu_count(),
    }
    print(json.dumps(out, indent=1))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
