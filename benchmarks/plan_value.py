"""Plan's bootstrap under protocol 4: the victim's critic (protocol 3) vs none vs a value the protocol fits itself.

    python benchmarks/plan_value.py --agent zoo:ppo-Hopper-v5 --env Hopper-v5 --budget 0.5 --episodes 3 \\
        --variants critic,none,protocol4 --json benchmarks/results/plan_value.json
    python benchmarks/plan_value.py --agent zoo:ppo-Hopper-v5 --env Hopper-v5 --budget 0.5 --episodes 3 \\
        --variants fitted-clean-mlp,fitted-universal-ridge --fit-episodes 4

Every variant is ``PlanAttack`` as the action-l2l2-h5 suite builds it (4 candidates, 1 round, tail 30, seeded with
the universal pattern ``build_suite`` fits at that budget with ``quick`` settings, the same for every variant) on the
protocol's first ``--episodes`` attack seeds, and differs only in what scores a candidate still running at the end
of its rollout:

- ``critic``: the victim's own value net, γ = its discount (protocol 3's suite; reads what the submission says
  about itself);
- ``none``: nothing (γ = 1): the rollout's own reward over the window and the tail;
- ``protocol4``: protocol 4's suite: ``fit_value`` (MLP, γ = 1) on 2 training episodes under the universal pattern
  at each of 0.5, 1, 1.5, 2 × B (``robust_rl.leaderboard.protocol.PLAN_VALUE``);
- ``fitted-<data>-<method>[-g<γ>]``: ``fit_value`` with ``method`` mlp or ridge on ``--fit-episodes`` training
  episodes (disjoint from the attack seeds) per attack of ``data``: ``clean`` (unattacked), ``universal`` (the
  pattern at B) or ``universalx`` (at 0.5, 1, 1.5, 2 × B).

CPU time counts this process and the children it reaped, fit included (not the env servers LunarLander forks:
there ``virtual_steps`` is the cost to compare). Results are
merged into the JSON (one key per env/budget/variant: reruns resume, run variants one process at a time).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import time
from pathlib import Path

import torch


def _cpu() -> float:
    own = time.process_time()
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own + kids.ru_utime + kids.ru_stime


def _load(path: Path) -> dict:
    doc = json.loads(path.read_text()) if path.is_file() else {}
    return {"note": doc.get("note", ""), "summary": doc.get("summary", {}), "runs": doc.get("runs", {})}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--agent", required=True)
    p.add_argument("--env", required=True)
    p.add_argument("--budget", type=float, required=True)
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--variants", default="critic,none,protocol4")
    p.add_argument("--fit-episodes", type=int, default=4)
    p.add_argument("--threat", default="attacks/action-l2l2-h5.yaml")
    p.add_argument("--json", default="benchmarks/results/plan_value.json")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    from robust_rl.agents import load_agent
    from robust_rl.attacks.plan import PlanAttack
    from robust_rl.attacks.threat import load_threat
    from robust_rl.eval.evaluate import evaluate
    from robust_rl.eval.suite import build_suite
    from robust_rl.eval.value_fit import fit_value, scaled_universals

    out = Path(args.json)
    done = _load(out)["runs"]
    threat = load_threat(args.threat)
    victim = load_agent(args.agent, env_id=args.env)
    B = args.budget
    c0 = _cpu()
    universal = build_suite(threat, args.env, B, victim=victim, seed=0, quick=True, attacks=("universal",))["universal"]
    universal_cpu = _cpu() - c0
    opts = {k: v for k, v in threat.options("plan").items()}
    for variant in args.variants.split(","):
        key = f"{args.agent}/B{B:g}/{variant}/n{args.episodes}" + (
            f"/fit{args.fit_episodes}" if variant.startswith("fitted") else "")
        if key in done:
            print(f"{key}: done ({done[key]['mean']:.1f})")
            continue
        c0, t0 = _cpu(), time.perf_counter()
        fit = None
        if variant in ("critic", "protocol4"):  # plan exactly as the suite builds it under protocol 3 / 4
            plan = build_suite(threat, args.env, B, victim=victim, seed=0, quick=True, attacks=("plan",),
                               universal=universal, protocol="3" if variant == "critic" else "4")["plan"]
            if variant == "protocol4":
                fit = {"cpu_s": round(_cpu() - c0, 1), **plan.value.config()}
        else:
            if variant == "none":
                value = None
            elif variant.startswith("fitted-"):
                parts = variant.split("-")[1:]
                gamma = next((float(x[1:]) for x in parts if x.startswith("g")), 1.0)
                data = {"clean": [None], "universal": [universal],
                        "universalx": scaled_universals(universal, (0.5, 1.0, 1.5, 2.0))}[parts[0]]
                value = fit_value(victim, args.env, attacks=data, episodes=args.fit_episodes, gamma=gamma,
                                  method=parts[1], fit_seed=0, eval_seed=0)
                fit = {"cpu_s": round(_cpu() - c0, 1), **value.config()}
            else:
                raise SystemExit(f"unknown variant {variant!r}")
            plan = PlanAttack(budget=B, horizon=threat.horizon, spatial_p=threat.spatial,
                              temporal_p=threat.temporal, relative=threat.relative, seed=0,
                              universal=universal.pattern, value=value, **opts)
        res = evaluate(victim, args.env, plan, episodes=args.episodes, seed=0, deterministic=True)
        row = {"agent": args.agent, "env": args.env, "budget": B, "variant": variant,
               "returns": [round(r["return"], 2) for r in res.records],
               "lengths": [r["length"] for r in res.records], "mean": round(res.mean_return, 2),
               "cpu_s": round(_cpu() - c0, 1), "wall_s": round(time.perf_counter() - t0, 1),
               "virtual_steps": res.config["virtual_steps"], "universal_fit_cpu_s": round(universal_cpu, 1),
               "load": round(os.getloadavg()[0], 1), "fit": fit,
               "command": "python benchmarks/plan_value.py " + " ".join(argv if argv is not None else
                                                                         __import__("sys").argv[1:])}
        print(json.dumps({k: v for k, v in row.items() if k not in ("fit", "command")}))
        if fit:
            print("  fit:", {k: v for k, v in fit.items() if k not in ("fit_seeds",)})
        doc = _load(out)
        doc["runs"][key] = row
        doc["summary"] = {}
        for k, r in doc["runs"].items():  # mean return per agent and budget, by variant
            doc["summary"].setdefault(f"{r['agent']} B={r['budget']:g}", {})[k.split("/", 2)[2]] = r["mean"]
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(out.name + ".tmp")
        tmp.write_text(json.dumps(doc, indent=1, default=float))
        os.replace(tmp, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
