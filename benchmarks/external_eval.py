"""An external evaluation of a leaderboard entry: one attack of the project, on the entry's own attack seeds.

The leaderboard ranks an entry by the lowest score over its own worst case and every external evaluation recorded
on it (``robust-rl leaderboard add-evaluation``). This script produces such an evaluation for a plan variant that
the protocol's suite does not run — by default plan bootstrapped with the agent's own critic (``value: critic``),
which protocol 4 leaves out so that scores depend on the policy's actions only — built as a budget cell builds
its plan (``build_suite`` with the cell's seed, so the same fitted universal pattern), with the overrides of
``--options``, and run on independent episodes re-seeded per episode seed, as the cells run them. The seeds are
checked against the entry's before anything is written.

    python benchmarks/external_eval.py --entry results/leaderboard/Hopper-v5__action-l2l2-h5/ppo-Hopper-v5.json \\
        --agent zoo:ppo-Hopper-v5 --budgets 0.1 --out results/leaderboard/external/ppo-Hopper-v5-plan-critic.json
    robust-rl leaderboard add-evaluation results/leaderboard/Hopper-v5__action-l2l2-h5/ppo-Hopper-v5.json \\
        results/leaderboard/external/ppo-Hopper-v5-plan-critic.json

CPU-heavy (one plan run per budget on 20 seeds): run under the shared lock.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import subprocess
import sys
import time
from pathlib import Path

from robust_rl.agents import load_agent
from robust_rl.eval.suite import build_suite
from robust_rl.eval.worst_case import evaluate_worst_case
from robust_rl.io import atomic_write
from robust_rl.leaderboard import protocol as P

sys.path.insert(0, str(Path(__file__).resolve().parent))
from plan_curve import like  # noqa: E402

DEFAULT_OPTIONS = {"value": "critic", "replan_every": 2, "warm_mean": True}


def plan_variant(base, **over):
    """A PlanAttack with every option of the suite's ``base`` plan (its pattern, fitted value, seed, replanning
    interval, LAS options), then ``over``."""
    return like(base, **{"replan_every": base.replan_every, "warm_mean": base.warm_mean, **over})


def _shown(agent: str) -> str:
    """``agent`` as the notes record it: relative to the repository when it lies inside it (entries hold no
    machine's absolute paths)."""
    root = Path(__file__).resolve().parents[1]
    try:
        return str(Path(agent).resolve().relative_to(root))
    except ValueError:
        return agent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--entry", required=True)
    ap.add_argument("--agent", required=True, help="what load_agent reads (zoo:NAME, or a zip with its statistics)")
    ap.add_argument("--budgets", type=float, nargs="+", default=None, help="default: the entry's grid")
    ap.add_argument("--options", default=json.dumps(DEFAULT_OPTIONS), help="plan overrides, JSON")
    ap.add_argument("--by", default="robust_rl maintainers (benchmarks/external_eval.py)")
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    entry = json.loads(Path(args.entry).read_text())
    over = json.loads(args.options)
    victim = load_agent(args.agent, env_id=entry["env"])
    budgets = args.budgets or [b["budget"] for b in entry["budgets"]]
    n = len(entry["seeds"]["attack"])
    out = {"by": args.by, "attack": "plan " + json.dumps(over, sort_keys=True),
           "date": dt.date.today().isoformat(),
           "commit": subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip(),
           "seeds": list(entry["seeds"]["attack"]), "budgets": []}
    cpu = {}
    for B in budgets:
        c0 = time.process_time()
        suite = build_suite(entry["threat"], entry["env"], B, victim=victim, attacks=("universal", "plan"),
                            seed=P.SEED, **P.plan_bootstrap(P.PROTOCOL_VERSION, entry["env"]))
        attack = plan_variant(suite["plan"], **over)
        wc = evaluate_worst_case(victim, entry["env"], {"plan": attack}, episodes=n, seed=P.SEED,
                                 deterministic=True, independent=True)
        if list(wc.seeds) != out["seeds"]:
            raise SystemExit(f"episode seeds {list(wc.seeds)[:3]}... differ from the entry's; nothing written")
        returns = [float(r["returns"]["plan"]) for r in wc.records]
        out["budgets"].append({"budget": float(B), "returns": returns})
        cpu[f"{B:g}"] = round(time.process_time() - c0, 1)
        out["notes"] = (f"benchmarks/external_eval.py --agent {_shown(args.agent)} --options '{json.dumps(over)}' "
                        f"(the suite's plan of each budget cell, these overrides, independent episodes); CPU-s per "
                        f"budget {cpu}")
        print(f"B={B}: mean {sum(returns) / n:.1f} ({cpu[f'{B:g}']} CPU-s)", flush=True)
        atomic_write(args.out, json.dumps(out, indent=1) + "\n", mkdir=True)


if __name__ == "__main__":
    main()
