"""Sweep throughput: episodes per second with 1 and 2 local workers, and the scaling between them.

The same small grid (zoo PPO LunarLander; nominal, random, MAS and LAS cells) runs into fresh folders with
1 and 2 workers, alternating, ``--repeats`` times; the median of each is reported with the ratio measured in
the same run. Usage:

    python benchmarks/sweep_throughput.py [--episodes 6] [--repeats 2] [--json benchmarks/results/sweep_throughput.json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

from robust_rl.eval.grid import parse_grid
from robust_rl.eval.sweep import sweep


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agent", default="zoo:ppo-LunarLanderContinuous-v3")
    parser.add_argument("--env", default=None, help="env id (needed when --agent is a path)")
    parser.add_argument("--episodes", type=int, default=6)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    agent = {"agent": args.agent, **({"env": args.env} if args.env else {})}
    grid = parse_grid({"name": "throughput", "agents": [agent], "attacks": ["none", "random", "mas", "las"],
                       "spatial": ["l2"], "temporal": ["l1", "l2"], "budgets": [3.0, 5.0], "horizons": [5],
                       "episodes": args.episodes, "seed": 0, "trace": []})
    n_cells = 1 + 2 + 2 + 4
    rates: dict[int, list[float]] = {1: [], 2: []}
    for _ in range(args.repeats):
        for workers in (1, 2):
            with tempfile.TemporaryDirectory() as tmp:
                t0 = time.perf_counter()
                sweep(grid, Path(tmp) / "out", workers=workers, progress=False)
                wall = time.perf_counter() - t0
            rates[workers].append(n_cells * args.episodes / wall)
            print(f"workers={workers}: {n_cells * args.episodes} episodes in {wall:.1f} s "
                  f"({rates[workers][-1]:.2f} episodes/s)", flush=True)
    one, two = statistics.median(rates[1]), statistics.median(rates[2])
    print("\n| workers | episodes/s (median) |\n|---:|---:|")
    print(f"| 1 | {one:.2f} |\n| 2 | {two:.2f} |")
    print(f"\nload average at the end: {', '.join(f'{x:.1f}' for x in os.getloadavg())} (2 cores)")
    print(f"scaling 2 vs 1 workers: {two / one:.2f}x ({n_cells} cells x {args.episodes} episodes, "
          f"{args.repeats} repeats)")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps({"episodes_per_s": {"1": rates[1], "2": rates[2]},
                                               "median": {"1": one, "2": two}, "scaling": two / one,
                                               "cells": n_cells, "episodes": args.episodes,
                                               "load_average": list(os.getloadavg())}, indent=1))


if __name__ == "__main__":
    main()
