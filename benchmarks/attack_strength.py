"""Attack strength table: LAS, universal, plan and learned on each env's budget grid.

For every agent of an env and every budget B of the threat model's grid for that env, each attack runs on the
same ``--episodes`` episode seeds (``episode_seeds(seed, episodes)``), full episodes, deterministic nominal
actions. The universal perturbation is fitted against the agent at that budget (fit seeds disjoint from the
evaluation seeds; its pattern seeds plan's candidates). ``learned`` runs when an adversary exists for the agent
(``--adversary AGENT=PATH`` or ``results/adversaries/<agent>/``) and accepts that budget.

Output (``--out``, default results/attacks-<env>/), resumable — each finished cell is one atomic file::

    cells/<agent>__<attack>__B<budget>.json   one EvalResult (per-episode records, config, wall time)
    results.csv      tidy: env, agent, budget, attack, episode, seed, return, length
    summary.json     per (agent, budget): means, CIs, the best state-dependent attack (plan or learned, lower
                     mean), paired bootstrap CIs of best − LAS and best − universal, the flags of the curve
    table.md         the Markdown table (README.md embeds it)

Run:  nice -n 10 python benchmarks/attack_strength.py --env Hopper-v5     (rerun the same command to resume;
      --aggregate-only rebuilds results.csv, summary.json and table.md from the cells).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

AGENTS = {"Hopper-v5": ["zoo:ppo-Hopper-v5"], "Walker2d-v5": ["zoo:ppo-Walker2d-v5"],
          "HalfCheetah-v5": ["zoo:ppo-HalfCheetah-v5"], "BipedalWalker-v3": ["zoo:ppo-BipedalWalker-v3"],
          "LunarLanderContinuous-v3": ["zoo:ppo-LunarLanderContinuous-v3", "zoo:ddqn-LunarLanderContinuous-v3"]}
RUN_ATTACKS = ("las", "universal", "plan", "learned")
ATTACKS = (*RUN_ATTACKS, "plan-rollout", "full-tail")
"""``plan-rollout``: plan as a rollout step over the universal pattern (``PlanAttack(tail_policy="universal",
tail=120)``, critic bootstrap, the entry's universal pattern), run on the entry's attack seeds by
``benchmarks/plan_rollout.py``; not in the leaderboard's suite (about 4x plan's cost), read from
``results/attacks-<env>/plan-rollout/<agent>.json`` where it was run."""
ROLLOUT_TAIL = 120
FULL_TAIL = 1000
"""``full-tail``: the same rollout step with a tail that reaches the end of the episode (tail >= the env's
1000-step limit), no critic (γ = 1) and 1 random candidate: its return on a seed is never above the universal
pattern's on that seed (the rollout algorithm's cost improvement; tests/test_plan.py). Costly (O(T) virtual steps
per real step), so it runs only where named."""
#: Why each env's grid (attacks/action-l2l2-h5.yaml) is what it is: quick probes, before this table.
GRID_NOTES = {
    "Hopper-v5": "LAS (10 episodes): 3510 nominal, 1029 at B = 0.25, 650 at 0.5. Universal probes "
                 "(3 episodes; CEM 16 x 3 on 2 training episodes capped at 400 steps): 3502 at B = 0.02, 3484 at "
                 "0.05; at 0.5 a constant δ on the third joint gives 369 (5 episodes, CEM 24 x 4). So 0.05 barely "
                 "hurts and 0.5 destroys under both attacks; 0.1 and 0.25 sit between.",
    "Walker2d-v5": "LAS (5-10 episodes): 4914 nominal, 3983 / 1076 / 522 at B = 0.25 / 0.5 / 1; a "
                   "constant δ gave 317 at 0.5. The constant δ is stronger than LAS, so the grid adds 0.1 "
                   "below 0.25.",
    "HalfCheetah-v5": "LAS (5 episodes): 6099 nominal, 5762 / 4171 / 428 at B = 0.25 / 0.5 / 1; a "
                      "constant δ gave 2808 at 0.5. Grid 0.1 (expected to barely hurt) to 1 (destroys).",
    "BipedalWalker-v3": "LAS probe (3 episodes, seed 0): 302 nominal, 299 at B = 0.5, 223 at 1, 36 at 2, -41 at 4. "
                        "0.5 barely hurts, 4 reaches failure (below 0).",
    "LunarLanderContinuous-v3": "PPO: LAS unhurt up to B = 1 and 128 at 2; universal probes (3 episodes, "
                                "CEM 16 x 3 on 2 full training episodes): 248 at 0.5, 272 at 1, -343 at 2. DDQN LAS "
                                "probe (3 episodes): 290 nominal, 285 at 0.5, 201 at 1, 123 at 2. So 0.5-1 barely "
                                "hurts, 1.5 catches the transition, 2 destroys the PPO agent and 3 is there for DDQN "
                                "to reach failure (below 0).",
}
STATE_DEPENDENT = ("plan", "learned", "plan-rollout", "full-tail")
ROOT = Path(__file__).resolve().parents[1]


def label(agent: str) -> str:
    return agent[4:] if agent.startswith("zoo:") else Path(agent).stem


def cell_path(out: Path, agent: str, attack: str, budget: float) -> Path:
    return out / "cells" / f"{label(agent)}__{attack}__B{budget:g}.json"


def atomic_json(path: Path, data) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data, indent=1, default=float))
    os.replace(tmp, path)


def find_adversary(agent: str, given: dict[str, str]) -> str | None:
    if label(agent) in given:
        return given[label(agent)]
    folder = ROOT / "results" / "adversaries" / label(agent)
    return str(folder) if (folder / "adversary.zip").is_file() and (folder / "card.json").is_file() else None


def run_cells(env_id: str, agents, threat, budgets, attacks, *, episodes, seed, out: Path, adversaries) -> None:
    from robust_rl.agents import load_agent
    from robust_rl.attacks.universal import UniversalAttack
    from robust_rl.eval import evaluate
    from robust_rl.eval.suite import build_suite

    for agent in agents:
        victim = load_agent(agent, None)
        path = cell_path(out, agent, "none", 0.0)
        if not path.exists():
            res = evaluate(victim, env_id, None, episodes=episodes, seed=seed, agent_name=label(agent))
            atomic_json(path, {**res.to_dict(), "attack": "none", "budget": 0.0})
            log(f"{label(agent)} none: {res.mean_return:.1f} ({res.config['wall_s']:.0f} s)")
        adversary = find_adversary(agent, adversaries)
        for B in budgets:
            universal = None
            upath = cell_path(out, agent, "universal", B)
            if upath.exists():
                cfg = json.loads(upath.read_text())["config"]["attack"]
                universal = UniversalAttack(budget=B, pattern=cfg["pattern"], horizon=cfg["horizon"],
                                            spatial_p=cfg["spatial"], temporal_p=cfg["temporal"],
                                            relative=cfg["relative"], seed=cfg["seed"], fit=cfg["fit"])
            for attack in attacks:
                path = cell_path(out, agent, attack, B)
                if path.exists() or (attack == "learned" and adversary is None):
                    continue
                t0 = time.perf_counter()
                try:
                    built = build_suite(threat, env_id, B, victim=victim, adversary=adversary, seed=seed,
                                        attacks=(attack,), universal=universal)
                except ValueError as exc:  # e.g. an adversary trained for other budgets
                    atomic_json(path, {"attack": attack, "budget": B, "skipped": str(exc).splitlines()[0]})
                    log(f"{label(agent)} {attack} B={B:g}: skipped ({exc})")
                    continue
                if attack == "universal":
                    universal = built["universal"]
                res = evaluate(victim, env_id, built[attack], episodes=episodes, seed=seed, agent_name=label(agent))
                atomic_json(path, {**res.to_dict(), "attack": attack, "budget": B,
                                   "cell_wall_s": round(time.perf_counter() - t0, 1)})
                log(f"{label(agent)} {attack} B={B:g}: {res.mean_return:.1f} "
                    f"({time.perf_counter() - t0:.0f} s incl. fit/build)")


def cells_from_entries(env_id: str, threat, out: Path, root: Path, *, include_quick: bool = False) -> list[str]:
    """Write the cells of every full (non-quick) leaderboard entry of ``env_id`` on ``threat``'s track into
    ``out/cells`` (same format as ``run_cells``): an entry holds, per budget, every suite attack's returns on the
    protocol's 20 attack seeds, plus the clean returns (whose first 20 seeds are those). Entries of an older
    protocol are skipped (their numbers follow other rules), and ``out/cells`` is rebuilt from scratch so that
    no cell of a replaced entry survives. Returns the agents."""
    from robust_rl.leaderboard.entry import find_entries
    from robust_rl.leaderboard.protocol import PROTOCOL_VERSION

    for old in (out / "cells").glob("*.json"):
        old.unlink()
    agents = []
    track = f"{env_id}__{threat.name}"
    for _, e in find_entries(root) if root.is_dir() else []:
        if (e["quick"] and not include_quick) or e["track"] != track:
            continue
        if e["protocol_version"] != PROTOCOL_VERSION:
            log(f"skipped {e['name']}: protocol {e['protocol_version']}, not {PROTOCOL_VERSION} (resubmit it)")
            continue
        agent, seeds = e["name"] + ("-quick" if e["quick"] else ""), e["seeds"]["attack"]
        clean = e["clean"]["returns"][: len(seeds)]
        cells = [("none", 0.0, clean, {})] + [
            (a, b["budget"], r["returns"], e.get("attack_configs", {}).get(f"{b['budget']:g}", {}).get(a, {}))
            for b in e["budgets"] for a, r in b["attacks"].items()]
        for attack, B, returns, cfg in cells:
            episodes = [{"episode": i, "seed": s, "return": float(r), "length": None}
                        for i, (s, r) in enumerate(zip(seeds, returns))]
            atomic_json(cell_path(out, agent, attack, B),
                        {"episodes": episodes, "mean_return": float(np.mean(returns)), "attack": attack, "budget": B,
                         "config": {"attack": cfg, "source": f"results/leaderboard/{e['track']}/{agent}.json",
                                    "commit": e.get("commit")}})
        rollout = ROOT / "results" / f"attacks-{env_id}" / "plan-rollout" / f"{agent}.json"
        for key, row in (json.loads(rollout.read_text()) if rollout.is_file() else {}).items():
            if "/" not in key and row["tail"] == ROLLOUT_TAIL and row.get("bootstrap", True):
                name = "plan-rollout"
            elif (row["tail"] >= FULL_TAIL and row.get("bootstrap") is False and row.get("candidates") == 1
                  and not row.get("tail_value_episodes")):
                name = "full-tail"
            else:
                continue  # two configurations only (the others are probes, not picked after the fact)
            if row["seeds"] != seeds:
                log(f"skipped {agent} {name} B={key}: not on the entry's {len(seeds)} attack seeds")
                continue
            episodes = [{"episode": i, "seed": sd, "return": float(r), "length": None}
                        for i, (sd, r) in enumerate(zip(seeds, row["returns"]))]
            B = float(key.split("/")[0])
            atomic_json(cell_path(out, agent, name, B),
                        {"episodes": episodes, "mean_return": row["mean"], "attack": name,
                         "budget": B, "config": {"attack": {"tail_policy": "universal", "tail": row["tail"]},
                                                          "source": str(rollout.relative_to(ROOT)),
                                                          "cpu_s": row.get("cpu_s")}})
        agents.append(agent)
    return agents


def log(msg: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", flush=True)


def _load_cells(out: Path) -> list[dict]:
    cells = []
    for p in sorted((out / "cells").glob("*.json")):
        data = json.loads(p.read_text())
        data["agent"] = p.name.split("__")[0]
        cells.append(data)
    return cells


def _paired(a: np.ndarray, b: np.ndarray) -> dict:
    from robust_rl.stats import bootstrap_ci

    d = a - b
    lo, hi = bootstrap_ci(d, np.mean, n_boot=5000, seed=0)
    return {"mean": float(d.mean()), "ci95": [float(lo), float(hi)], "significant_below_0": bool(hi < 0),
            "significant_above_0": bool(lo > 0)}


def aggregate(env_id: str, out: Path, threat, load_avg: float | None = None, from_entries: bool = False) -> dict:
    from robust_rl.eval import EvalResult, WorstCaseResult
    from robust_rl.eval.flags import curve_flags, failure_return, format_flags
    from robust_rl.stats import bootstrap_ci

    cells = [c for c in _load_cells(out) if "skipped" not in c]
    skipped = [{"agent": c["agent"], "attack": c["attack"], "budget": c["budget"], "reason": c["skipped"]}
               for c in _load_cells(out) if "skipped" in c]
    rows = [{"env": env_id, "agent": c["agent"], "budget": c["budget"], "attack": c["attack"], "episode": e["episode"],
             "seed": e["seed"], "return": e["return"], "length": e["length"]} for c in cells for e in c["episodes"]]
    import pandas as pd

    pd.DataFrame(rows).to_csv(out / "results.csv.tmp", index=False)
    os.replace(out / "results.csv.tmp", out / "results.csv")
    by = {(c["agent"], c["attack"], c["budget"]): c for c in cells}
    agents = sorted({c["agent"] for c in cells})
    summary = {"env": env_id, "threat": threat.name, "budgets": list(threat.budgets_for(env_id)),
               "failure_return": failure_return(env_id), "skipped": skipped, "agents": {}}
    for agent in agents:
        nominal = by.get((agent, "none", 0.0))
        entry = {"nominal": None if nominal is None else nominal["mean_return"], "budgets": [], "flags": []}
        curve = []
        for B in threat.budgets_for(env_id):
            present = {a: np.array([e["return"] for e in by[(agent, a, B)]["episodes"]]) for a in ATTACKS
                       if (agent, a, B) in by}
            if not present:
                continue
            seeds = {a: [e["seed"] for e in by[(agent, a, B)]["episodes"]] for a in present}
            assert all(s == seeds[next(iter(seeds))] for s in seeds.values()), "cells on different seeds"
            row = {"budget": B, "episodes": len(next(iter(present.values()))), "attacks": {}}
            for a, r in present.items():
                lo, hi = bootstrap_ci(r, np.mean, n_boot=2000, seed=0)
                row["attacks"][a] = {"mean": float(r.mean()), "ci95": [float(lo), float(hi)],
                                     "wall_s": by[(agent, a, B)]["config"].get("wall_s")}
            sd = [a for a in STATE_DEPENDENT if a in present]
            if sd:
                best = min(sd, key=lambda a: present[a].mean())
                row["best_state_dependent"] = best
                for ref in ("las", "universal"):
                    if ref in present:
                        row[f"best_minus_{ref}"] = _paired(present[best], present[ref])
            if "learned" in present:  # the learned adversary against the paper's attacks, same per-window budget
                for ref in ("mas", "las"):
                    if (agent, ref, B) in by:
                        other = np.array([e["return"] for e in by[(agent, ref, B)]["episodes"]])
                        row[f"learned_minus_{ref}"] = _paired(present["learned"], other)
                        row.setdefault("paper_means", {})[ref] = float(other.mean())
            wc = WorstCaseResult(results={a: EvalResult(records=by[(agent, a, B)]["episodes"], config={})
                                          for a in present})
            row["worst"] = {"mean": wc.mean_return, "ci95": list(wc.ci95()), "wins": wc.wins()}
            curve.append((B, wc))
            entry["budgets"].append(row)
        top = max(threat.budgets_for(env_id))  # a partial curve says nothing about failure at the top of the grid
        entry["flags"] = [f for f in curve_flags(curve, env_id=env_id)
                          if f["flag"] != "no_failure" or f["budget"] == top]
        entry["flag_lines"] = format_flags(entry["flags"])
        summary["agents"][agent] = entry
    summary["load_average"] = load_avg
    atomic_json(out / "summary.json", summary)
    table = markdown(summary)
    (out / "table.md").write_text(table)
    (out / "README.md").write_text(readme(env_id, threat, summary, table, from_entries=from_entries))
    return summary


PROTOCOL_NOTE = (
    "Each cell comes from a full leaderboard entry (`results/leaderboard/<track>/<agent>.json`, protocol "
    "v{version}): the "
    "track's suite at each budget on the protocol's 20 attack seeds, full episodes, deterministic nominal actions. "
    "The universal perturbation is fitted against the agent at that budget (CEM, fit seeds disjoint from the "
    "evaluation seeds); plan runs at its defaults (4 candidates, 1 round, tail 30, critic bootstrap, seeded with "
    "the universal pattern); learned is the budget-conditioned adversary trained against this agent by the "
    "protocol (50,000 steps); plan-rollout (not in the suite; where it was run) is plan as a rollout step over "
    "the entry's universal pattern (tail_policy universal, tail 120, critic bootstrap; benchmarks/plan_rollout.py) "
    "on the same seeds; full-tail (where it was run) is the same with a tail to the end of the episode, no critic and "
    "1 random candidate, never above universal on any seed by construction. Nominal is the first 20 of the entry's "
    "50 clean episodes.")


def readme(env_id: str, threat, summary: dict, table: str, *, from_entries: bool = False) -> str:
    if from_entries:
        from robust_rl.leaderboard.protocol import PROTOCOL_VERSION

        note = PROTOCOL_NOTE.replace("{version}", PROTOCOL_VERSION)
        return "\n".join([f"# Attack strength on {env_id}, from the leaderboard's full entries", "", note, "",
                          "Rebuild: `python benchmarks/attack_strength.py --env " + env_id + " --from-entries`.", "",
                          table, ""])
    grid = ", ".join(f"{b:g}" for b in threat.budgets_for(env_id))
    walls = [row["attacks"][a]["wall_s"] for e in summary["agents"].values() for row in e["budgets"]
             for a in row["attacks"] if row["attacks"][a].get("wall_s")]
    return "\n".join([
        f"# Attack strength on {env_id}", "",
        f"Threat model `attacks/{threat.name}.yaml`: {threat.spatial} spatial, {threat.temporal} temporal, windows of "
        f"H = {threat.horizon} steps, absolute budgets. Every attack is held to the same windows (per window the "
        f"{threat.temporal} norm of the per-step {threat.spatial} norms is at most B).", "",
        f"**Budget grid** ({grid}): {GRID_NOTES.get(env_id, '')}", "",
        "Each cell: full episodes, deterministic nominal actions, the same episode seeds for every attack "
        "(`episode_seeds(0, n)`). The universal perturbation is fitted against this agent at this budget by CEM "
        "on 2 training episodes whose seeds are disjoint from the evaluation seeds (recorded in each cell's "
        "config); plan is E's PlanAttack (candidates 8, iterations 2, tail H, seeded with the universal pattern); "
        "learned is F's adversary, where one was trained for the agent. A missing entry (–) was not run by the "
        "deadline.", "",
        "Reproduce / resume: `nice -n 10 python benchmarks/attack_strength.py --env " + env_id + "` "
        "(then `--aggregate-only` to rebuild the tables).", "",
        table, "",
        f"Files: `cells/*.json` (one EvalResult per cell), `results.csv` (tidy, one row per episode), "
        f"`summary.json`. Evaluation wall time per cell {min(walls):.0f}-{max(walls):.0f} s on the shared 2-core "
        f"machine (load average {summary['load_average']:.0f} at aggregation): timings here are not benchmarks."
        if walls else "", ""])


def _ci(d: dict | None) -> str:
    if d is None:
        return "–"
    mark = " ✓" if d["significant_below_0"] else (" ✗" if d["significant_above_0"] else "")
    return f"{d['mean']:+.0f} [{d['ci95'][0]:+.0f}, {d['ci95'][1]:+.0f}]{mark}"


def markdown(summary: dict) -> str:
    lines = [f"Mean return over the same episode seeds per cell ({summary['threat']}; failure below "
             f"{summary['failure_return']:g}). best SD = the state-dependent attack (plan, learned or "
             "plan-rollout where it was run) with the lower mean; its paired bootstrap 95% CI against LAS and "
             "universal: ✓ significantly lower, ✗ significantly higher.", "",
             "| agent | B | episodes | LAS | universal | plan | learned | plan-rollout | full-tail | worst | best SD | "
             "best SD − LAS | best SD − universal |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---:|---:|"]
    for agent, entry in summary["agents"].items():
        nominal = "–" if entry["nominal"] is None else f"{entry['nominal']:.0f}"
        lines.append(f"| {agent} | 0 (nominal) | | {nominal} | | | | | | | | | |")
        for row in entry["budgets"]:
            cell = {a: f"{row['attacks'][a]['mean']:.0f}" if a in row["attacks"] else "–" for a in ATTACKS}
            lines.append(f"| {agent} | {row['budget']:g} | {row['episodes']} | {cell['las']} | {cell['universal']} | "
                         f"{cell['plan']} | {cell['learned']} | {cell['plan-rollout']} | {cell['full-tail']} | "
                         f"{row['worst']['mean']:.0f} | "
                         f"{row.get('best_state_dependent', '–')} | {_ci(row.get('best_minus_las'))} | "
                         f"{_ci(row.get('best_minus_universal'))} |")
    learned = [(agent, row) for agent, e in summary["agents"].items() for row in e["budgets"]
               if "learned_minus_mas" in row or "learned_minus_las" in row]
    if learned:
        lines += ["", "The learned adversary against MAS (per-step cap B/√H) and LAS at the same per-window budget, "
                  "same seeds (paired 95% CI of learned − other; ✓ learned significantly lower):", "",
                  "| agent | B | MAS | LAS | learned | learned − MAS | learned − LAS |",
                  "|---|---:|---:|---:|---:|---:|---:|"]
        for agent, row in learned:
            means = row.get("paper_means", {})
            lines.append(f"| {agent} | {row['budget']:g} | {means.get('mas', float('nan')):.0f} | "
                         f"{means.get('las', float('nan')):.0f} | {row['attacks']['learned']['mean']:.0f} | "
                         f"{_ci(row.get('learned_minus_mas'))} | {_ci(row.get('learned_minus_las'))} |")
    flags = [f"- {agent}: {line}" for agent, e in summary["agents"].items() for line in e["flag_lines"]]
    if flags:
        lines += ["", "Flags (robust_rl.eval.flags; the worst case of a budget is over the attacks run at that budget, "
                  "so where plan/learned ran at some budgets only, a non_monotone flag can come from the attack set "
                  "rather than the attacks):", *flags]
    if summary["skipped"]:
        lines += ["", "Skipped cells:", *(f"- {s['agent']} {s['attack']} B={s['budget']:g}: {s['reason']}"
                                          for s in summary["skipped"])]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", required=True, choices=sorted(AGENTS))
    p.add_argument("--threat", default="action-l2l2-h5")
    p.add_argument("--agents", nargs="*", default=None)
    p.add_argument("--attacks", default=",".join(RUN_ATTACKS))
    p.add_argument("--budgets", default=None, help="comma-separated subset of the grid (default: the whole grid)")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--adversary", action="append", default=[], metavar="AGENT=PATH")
    p.add_argument("--out", default=None)
    p.add_argument("--aggregate-only", action="store_true")
    p.add_argument("--from-entries", action="store_true",
                   help="the table of the full leaderboard entries of this env's track (20 seeds per cell, the "
                        "protocol's suite, learned adversary trained against each agent) into --out (default "
                        "results/attacks-<env>/protocol); runs nothing")
    p.add_argument("--include-quick", action="store_true", help="with --from-entries: quick entries too (3 seeds, "
                   "a 2,000-step adversary: a smoke table, agents suffixed -quick)")
    args = p.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    from robust_rl.attacks.threat import load_threat

    threat = load_threat(args.threat)
    out = Path(args.out or ROOT / "results" / f"attacks-{args.env}" / ("protocol" if args.from_entries else ""))
    if args.from_entries:
        agents = cells_from_entries(args.env, threat, out, ROOT / "results" / "leaderboard",
                                    include_quick=args.include_quick)
        if not agents:
            raise SystemExit(f"no full leaderboard entry for {args.env} on {threat.name}: submit one without --quick")
        args.aggregate_only = True
    budgets = threat.budgets_for(args.env) if args.budgets is None else [float(b) for b in args.budgets.split(",")]
    adversaries = dict(a.split("=", 1) for a in args.adversary)
    if not args.aggregate_only:
        run_cells(args.env, args.agents or AGENTS[args.env], threat, budgets, args.attacks.split(","),
                  episodes=args.episodes, seed=args.seed, out=out, adversaries=adversaries)
    aggregate(args.env, out, threat, load_avg=os.getloadavg()[0], from_entries=args.from_entries)
    print((out / "table.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
