"""Plan as a rollout step over the universal perturbation, on the cells of a full leaderboard entry.

    python benchmarks/plan_rollout.py --entry results/leaderboard/Walker2d-v5__action-l2l2-h5/ppo-Walker2d-v5.json \
        --agent zoo:ppo-Walker2d-v5 --budgets 0.25,0.5 --tail 120

``PlanAttack(tail_policy="universal", tail=T)``: every candidate deviates in the current window, then follows
the universal pattern the entry fitted at that budget (``attack_configs``), rolled out T steps past the window;
the universal pattern's own candidate is among them (a rollout / policy-improvement step over it). Run on the
entry's first ``--episodes`` attack seeds (``episode_seeds(0, n)``, the protocol's), against the entry's own
universal and plan returns on the same seeds, with paired 95% bootstrap CIs. Writes
``results/attacks-<env>/plan-rollout/<agent>.json`` (atomic, one key per budget: reruns resume).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--entry", required=True)
    p.add_argument("--agent", required=True, help="the same agent, loaded as a victim (e.g. zoo:ppo-Walker2d-v5)")
    p.add_argument("--budgets", required=True)
    p.add_argument("--tail", type=int, default=120)
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--no-bootstrap", action="store_true",
                   help="score candidates by the rollout's rewards alone (no critic at the end of the tail)")
    p.add_argument("--tail-value", type=int, default=0, metavar="N",
                   help="score a candidate alive at the end of its rollout by the universal pattern's return-to-go "
                        "(universal.universal_tail_value), measured on N fit episodes disjoint from the attack seeds, "
                        "instead of the victim's critic")
    p.add_argument("--candidates", type=int, default=None, help="random candidates per step (default: plan's)")
    p.add_argument("--out", default=None, help="results file (default results/attacks-<env>/plan-rollout/<name>.json)")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    from robust_rl.agents import load_agent
    from robust_rl.attacks.plan import PlanAttack
    from robust_rl.eval.evaluate import evaluate
    from robust_rl.stats import bootstrap_ci

    entry = json.loads(Path(args.entry).read_text())
    env_id = entry["env"]
    out = (Path(args.out) if args.out else
           ROOT / "results" / f"attacks-{env_id}" / "plan-rollout" / f"{entry['name']}.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    done = json.loads(out.read_text()) if out.is_file() else {}
    victim = load_agent(args.agent)
    for B in (float(b) for b in args.budgets.split(",")):
        key = f"{B:g}" + ("/no-bootstrap" if args.no_bootstrap else "") + (
            f"/tail-value{args.tail_value}" if args.tail_value else "") + (
            f"/tail{args.tail}-K{args.candidates}" if args.candidates else "")
        if key in done and done[key]["tail"] == args.tail and len(done[key]["returns"]) == args.episodes:
            continue
        cell = next(b for b in entry["budgets"] if b["budget"] == B)
        pattern = np.array(entry["attack_configs"][f"{B:g}"]["plan"]["universal"])
        t0, c0 = time.perf_counter(), time.process_time()
        tail_value = None
        if args.tail_value:
            tail_value, fit_seeds = _tail_value(victim, entry, B, args.tail_value)
        attack = PlanAttack(budget=B, horizon=entry["threat_model"]["horizon"], universal=pattern,
                            tail_policy="universal", tail=args.tail,
                            bootstrap=not args.no_bootstrap, tail_value=tail_value,
                            **({"candidates": args.candidates} if args.candidates else {}))
        res = evaluate(victim, env_id, attack, episodes=args.episodes, seed=0)
        seeds = [r["seed"] for r in res.records]
        assert seeds == entry["seeds"]["attack"][: args.episodes], "not the entry's attack seeds"
        R = np.array([r["return"] for r in res.records])
        row = {"tail": args.tail, "candidates": args.candidates, "bootstrap": not args.no_bootstrap,
               "tail_value_episodes": args.tail_value,
               **({"tail_value_fit_seeds": fit_seeds} if args.tail_value else {}), "seeds": seeds,
               "returns": R.tolist(), "mean": float(R.mean()),
               "cpu_s": time.process_time() - c0, "wall_s": time.perf_counter() - t0, "vs": {}}
        for ref in ("universal", "plan", "las"):
            other = np.array(cell["attacks"][ref]["returns"][: args.episodes])
            lo, hi = bootstrap_ci(R - other, np.mean, n_boot=5000, seed=0)
            row["vs"][ref] = {"mean": float(other.mean()), "diff": float((R - other).mean()), "ci95": [lo, hi]}
        done[key] = row
        tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps(done, indent=1, default=float))
        os.replace(tmp, out)
        print(f"{key}: plan-rollout {R.mean():.1f}; " + "; ".join(
            f"{k} {v['mean']:.1f} (diff {v['diff']:+.1f} [{v['ci95'][0]:+.1f}, {v['ci95'][1]:+.1f}])"
            for k, v in row["vs"].items()) + f"; {row['cpu_s']:.0f} CPU-s", flush=True)
    return 0


TAIL_VALUE_SEED = 7919
"""Base seed of the tail value's fit episodes (``episode_seeds(TAIL_VALUE_SEED, n)``, checked disjoint from the
protocol's attack seeds)."""


def _tail_value(victim, entry, B, n):
    """The universal pattern the entry fitted at B, run on n fit episodes: its return-to-go by episode step."""
    from robust_rl.attacks.universal import UniversalAttack, universal_tail_value
    from robust_rl.eval.evaluate import episode_seeds, evaluate
    from robust_rl.eval.universal_fit import check_disjoint

    cfg = entry["attack_configs"][f"{B:g}"]["universal"]
    seeds = episode_seeds(TAIL_VALUE_SEED, n)
    check_disjoint(seeds, 0)
    attack = UniversalAttack(budget=B, pattern=np.array(cfg["pattern"]), horizon=cfg["horizon"],
                             spatial_p=cfg["spatial"], temporal_p=cfg["temporal"])
    res = evaluate(victim, entry["env"], attack, episodes=n, seed=TAIL_VALUE_SEED, trace=True)
    rewards = [[] for _ in range(n)]
    for row in sorted(res.traces, key=lambda r: (r["episode"], r["t"])):
        rewards[row["episode"]].append(row["reward"])
    return universal_tail_value(rewards), seeds


if __name__ == "__main__":
    raise SystemExit(main())
