"""Hardened (ATLA) agents vs the vanilla agent on the same cells: per budget worst case, degradation, AUC.

    python benchmarks/atla_table.py --hardened results/hardened-atla-lunarlander \
        --vanilla results/attacks-LunarLanderContinuous-v3 --env LunarLanderContinuous-v3

Reads ``cells/<agent>__<attack>__B<budget>.json`` written by benchmarks/attack_strength.py (same protocol
for both folders: ``episode_seeds(0, n)``, universal fitted against each agent at each budget). Worst case per
cell = mean over seeds of the per-seed minimum over the attacks present at that budget (never the minimum of
means), over the attacks that every agent has a cell for at that budget.
AUC = mean over the budgets where every agent has a worst case of the leaderboard-normalised worst case
(robust_rl.leaderboard.normalise; NOT the leaderboard protocol: 10 episodes, LAS + universal only, no learned
adversary refitted). Prints Markdown; ``--json`` writes the numbers.
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import numpy as np


def load(folder: Path) -> dict:
    cells: dict = defaultdict(dict)
    for p in sorted((folder / "cells").glob("*.json")):
        d = json.loads(p.read_text())
        if not isinstance(d.get("episodes"), list):
            continue
        agent, attack, _b = p.stem.split("__")
        cells[agent][(attack, float(d["budget"]))] = {r["seed"]: r["return"] for r in d["episodes"]}
    return cells


def worst(cells: dict, budget: float, allowed=None):
    per = [v for (a, b), v in cells.items() if b == budget and a != "none" and (allowed is None or a in allowed)]
    if not per:
        return None, []
    seeds = sorted(set.intersection(*[set(v) for v in per]))
    mins = [min(v[s] for v in per) for s in seeds]
    names = sorted(a for (a, b) in cells if b == budget and a != "none" and (allowed is None or a in allowed))
    return float(np.mean(mins)), names


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hardened", required=True)
    ap.add_argument("--vanilla", required=True)
    ap.add_argument("--vanilla-agent", default="ppo-LunarLanderContinuous-v3",
                    help="the vanilla agent's label in --vanilla")
    ap.add_argument("--env", default="LunarLanderContinuous-v3")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    from robust_rl.attacks.threat import load_threat
    from robust_rl.leaderboard.normalise import normalise

    grid = load_threat("action-l2l2-h5").budgets_for(args.env)
    agents = {args.vanilla_agent: load(Path(args.vanilla))[args.vanilla_agent], **load(Path(args.hardened))}
    rows, out = [], {"env_id": args.env, "grid": list(grid), "agents": {}}
    # The same attacks for every agent at a budget: those every agent has a cell for.
    allowed = {b: set.intersection(*[{a for (a, bb) in c if bb == b and a != "none"} for c in agents.values()])
               for b in grid}
    common = [b for b in grid if allowed[b]]
    for name, cells in agents.items():
        nominal = float(np.mean(list(cells[("none", 0.0)].values())))
        entry = {"nominal": nominal, "budgets": {}}
        for b in grid:
            w, names = worst(cells, b, allowed[b])
            if w is not None:
                entry["budgets"][str(b)] = {"worst": w, "attacks": names, "degradation": w - nominal}
        entry["auc_common"] = float(np.mean([normalise(args.env, entry["budgets"][str(b)]["worst"]) for b in common]))
        out["agents"][name] = entry
    out["auc_budgets"] = common
    head = "| agent | nominal | " + " | ".join(f"B={b:g}" for b in grid) + " | AUC (B in " + \
        ", ".join(f"{b:g}" for b in common) + ") |"
    rows.append(head)
    rows.append("|---|---:|" + "---:|" * len(grid) + "---:|")
    for name, e in out["agents"].items():
        cells_txt = []
        for b in grid:
            c = e["budgets"].get(str(b))
            tag = "+".join(a[:3].upper() for a in c["attacks"]) if c else ""
            cells_txt.append("–" if c is None else f"{c['worst']:.0f} ({tag})")
        rows.append(f"| {name} | {e['nominal']:.1f} | " + " | ".join(cells_txt) + f" | {e['auc_common']:.3f} |")
    print("\n".join(rows))
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
