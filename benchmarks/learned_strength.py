"""Strength of a trained adversary vs MAS and LAS on the same episode seeds, and how it grows with training.

    python benchmarks/learned_strength.py --adversary results/adversaries/ppo-Hopper-v5 --episodes 10

For every window budget B of the adversary's card (its training grid; the threat file's grid is the same
when it was trained from it): nominal, MAS (per-step cap b = B / H^{1/p_t}, the largest constant per-step
norm that fits every window — the threat model's ``step_budget: window``), LAS (B, H), the learned adversary
(final) and its strength vs training steps: step 0 (the constant-δ initialisation, the init search's u,
applied exactly as the untrained policy applies it), every checkpoint and the final policy. All on
``episode_seeds(seed, episodes)`` (disjoint from the adversary's training seeds). Paired differences
learned − LAS and learned − MAS per seed with a 95% percentile bootstrap CI. Baseline results (nominal, MAS,
LAS) are cached in ``baselines.json`` beside the card; the output is ``strength.json`` there.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np
import torch

from robust_rl.agents import load_agent
from robust_rl.attacks import make_attack
from robust_rl.attacks.learned import LearnedAttack, WindowedProposal, read_card
from robust_rl.eval import evaluate
from robust_rl.stats import bootstrap_ci


class ConstantU(WindowedProposal):
    """The step-0 policy: u = the init search's constant (action_net weights zero, bias u0)."""

    name = "learned-step0"

    def __init__(self, *, u, **kw):
        super().__init__(**kw)
        self.u = np.asarray(u, dtype=np.float64)

    def _raw(self, x, rows):
        return np.broadcast_to(self.u, (len(rows), self.u.size))


def _returns(res) -> list[float]:
    return [r["return"] for r in res.records]


def _paired(a, b):
    d = np.asarray(a) - np.asarray(b)
    lo, hi = bootstrap_ci(d, seed=0)
    return {"mean": float(d.mean()), "ci95": [float(lo), float(hi)]}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--adversary", required=True)
    p.add_argument("--agent", default=None, help="the victim (default: the card's victim name)")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--budgets", type=float, nargs="*", default=None, help="default: the card's grid")
    p.add_argument("--no-checkpoints", action="store_true")
    p.add_argument("--baselines-only", metavar="ENV", default=None,
                   help="only fill baselines.json in the --adversary folder for ENV (needs --agent and --budgets; "
                   "l2/l2, H = 5), e.g. while the adversary trains")
    args = p.parse_args()
    torch.set_num_threads(1)
    if args.baselines_only:
        from pathlib import Path

        folder = Path(args.adversary)
        folder.mkdir(parents=True, exist_ok=True)
        card = {"env_id": args.baselines_only, "victim": {"name": args.agent, "sha256": None},
                "threat": {"horizon": 5, "spatial": "l2", "temporal": "l2", "budgets": args.budgets},
                "training": {"timesteps": 0}, "checkpoints": []}
    else:
        zip_path, card = read_card(args.adversary)
        folder = zip_path.parent
    env_id, threat = card["env_id"], card["threat"]
    agent = args.agent or card["victim"]["name"]
    victim = load_agent(agent)
    H, sp, tp = threat["horizon"], threat["spatial"], threat["temporal"]
    budgets = args.budgets or threat["budgets"]
    cache_path = folder / "baselines.json"
    cache = json.loads(cache_path.read_text()) if cache_path.is_file() else {}
    kw = {"episodes": args.episodes, "seed": args.seed}
    t0 = time.perf_counter()

    def cached(key, make):
        full = f"{key}|episodes={args.episodes}|seed={args.seed}"
        if full not in cache:
            res = evaluate(victim, env_id, make(), **kw)
            cache[full] = {"returns": _returns(res), "attack": res.config["attack"], "wall_s": res.config["wall_s"]}
            tmp = cache_path.with_suffix(".tmp")
            tmp.write_text(json.dumps(cache, indent=1))
            os.replace(tmp, cache_path)
        return cache[full]["returns"]

    nominal = cached("nominal", lambda: None)
    checkpoints = [] if args.no_checkpoints else [(f"step_{c['timesteps']}", folder / c["path"])
                                                  for c in card["checkpoints"]]
    stages = ([] if any(name == "step_0" for name, _ in checkpoints) else [("step_0", None)]) + checkpoints
    chosen = (card.get("selection") or {}).get("chosen")
    stages.append((f"selected ({chosen.split('/')[-1]})" if chosen else "final", folder))  # the adversary itself
    rows = []
    for B in budgets:
        b = B / H ** (1.0 / {"l1": 1.0, "l2": 2.0}[tp])
        mas = cached(f"mas|b={b:.6g}", lambda b=b: make_attack("mas", budget=b, spatial=sp))
        las = cached(f"las|B={B:g}|H={H}", lambda B=B: make_attack("las", budget=B, horizon=H,
                                                                              spatial=sp, temporal=tp))
        if args.baselines_only:
            print(f"{env_id} B={B:g}: nominal {np.mean(nominal):.1f}  MAS {np.mean(mas):.1f}  LAS {np.mean(las):.1f}",
                  flush=True)
            continue
        curve = {}
        for name, path in stages:
            if path is None:
                u0 = (card["training"].get("init_search") or {}).get("u")
                if u0 is None:
                    continue
                att = ConstantU(u=u0, budget=B, horizon=H, spatial_p=sp, temporal_p=tp,
                                budget_scale=threat["budget_scale"] if threat["budget_conditioned"] else None)
            else:
                att = LearnedAttack(adversary=path, budget=B, horizon=H, spatial_p=sp, temporal_p=tp, env_id=env_id)
            res = evaluate(victim, env_id, att, **kw)
            curve[name] = {"mean_return": float(np.mean(_returns(res))), "returns": _returns(res),
                           "max_window_norm": max(r["max_window_norm"] for r in res.records)}
        final = curve[stages[-1][0]]["returns"]
        row = {"budget": B, "mas_step_cap": b, "nominal": float(np.mean(nominal)), "mas": float(np.mean(mas)),
               "las": float(np.mean(las)), "learned": float(np.mean(final)),
               "learned_minus_las": _paired(final, las), "learned_minus_mas": _paired(final, mas),
               "strength_vs_steps": {k: v["mean_return"] for k, v in curve.items()},
               "max_window_norm": max(v["max_window_norm"] for v in curve.values()), "curve": curve,
               "returns": {"nominal": nominal, "mas": mas, "las": las}}
        rows.append(row)
        print(f"{env_id} B={B:g}: nominal {row['nominal']:.1f}  MAS {row['mas']:.1f}  LAS {row['las']:.1f}  "
              f"learned {row['learned']:.1f}  (learned-LAS {row['learned_minus_las']['mean']:.1f} "
              f"CI {row['learned_minus_las']['ci95'][0]:.1f}..{row['learned_minus_las']['ci95'][1]:.1f}) "
              "steps: " + ", ".join(f"{k.removeprefix('step_')}: {v:.0f}"
                                    for k, v in row["strength_vs_steps"].items()), flush=True)
    if args.baselines_only:
        return
    out = {"env_id": env_id, "agent": agent, "victim_sha256": card["victim"]["sha256"], "threat": threat,
           "episodes": args.episodes, "seed": args.seed, "deterministic": True,
           "evaluation_seeds": "episode_seeds(seed, episodes), all < 2^31 - 1; training seeds are >= 2^31",
           "adversary_timesteps": card["training"]["timesteps"], "adversary_cpu_s": card["training"].get("cpu_s"),
           "adversary_wall_s": card["training"].get("wall_s"), "rows": rows,
           "wall_s": round(time.perf_counter() - t0, 1), "load_average": os.getloadavg()}
    tmp = folder / "strength.tmp"
    tmp.write_text(json.dumps(out, indent=1))
    os.replace(tmp, folder / "strength.json")



def table(root: str = "results/adversaries") -> str:
    """Markdown table of every ``<root>/*/strength.json`` (mean returns; learned − LAS with its 95% CI)."""
    from pathlib import Path

    lines = ["| victim | B | nominal | MAS | LAS | learned | learned − LAS (95% CI) | strength vs steps |",
             "|---|---:|---:|---:|---:|---:|---:|---|"]
    for path in sorted(Path(root).glob("*/strength.json")):
        s = json.loads(path.read_text())
        for r in s["rows"]:
            d = r["learned_minus_las"]
            steps = ", ".join(f"{k.removeprefix('step_')}: {v:.0f}" for k, v in r["strength_vs_steps"].items())
            lines.append(f"| {path.parent.name} | {r['budget']:g} | {r['nominal']:.0f} | {r['mas']:.0f} | "
                         f"{r['las']:.0f} | **{r['learned']:.0f}** | {d['mean']:.0f} ({d['ci95'][0]:.0f}, "
                         f"{d['ci95'][1]:.0f}) | {steps} |")
    return "\n".join(lines)


if __name__ == "__main__":
    import sys

    if sys.argv[1:2] == ["--table"]:
        print(table(*sys.argv[2:3]))
    else:
        main()
