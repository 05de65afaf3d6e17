"""The learned adversary's discount and initialisation, on the cells of a full leaderboard entry.

    E=results/leaderboard/LunarLanderContinuous-v3__action-l2l2-h5/ppo-LunarLanderContinuous-v3.json
    python benchmarks/learned_gamma.py --entry $E --agent zoo:ppo-LunarLanderContinuous-v3 --gamma 0.999
    python benchmarks/learned_gamma.py --entry $E --agent zoo:ppo-LunarLanderContinuous-v3 --init plan

The protocol trains its adversary with PPO's γ = 0.99 (``train.adversary.PPO_DEFAULTS``): an effective horizon
of about 100 steps. The attacker's objective is the victim's undiscounted episode return, and where the worst
attack is slow (LunarLander at B = 3: the universal pattern holds the main engine on and the lander climbs away
for the rest of the episode, −1334 against the learned adversary's −487) a 100-step horizon prefers a quick
crash (−100) to a slow one. This trains the same adversary as the protocol (``train_adversary``: the entry's
budget grid, threat model, ``timesteps`` and seed) with another γ, and evaluates it at every budget on the
entry's attack seeds (``episode_seeds(0, 20)``), against the entry's own learned, universal and plan returns on
the same seeds (paired 95% bootstrap CIs). Writes ``results/attacks-<env>/learned-gamma/<agent>.json``
(atomic, one key per γ: reruns resume).

``--init plan`` trains it from a behaviour-cloned copy of the planning attack instead of the constant δ alone
(``robust_rl.train.distill``), everything else the protocol's; it is compared with the entry's MAS and LAS too
(the learned adversary's target) and written to ``results/attacks-<env>/learned-distill/<agent>.json``.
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
    p.add_argument("--agent", required=True, help="the same agent, loaded as a victim (e.g. zoo:ppo-Hopper-v5)")
    p.add_argument("--gamma", type=float, default=0.99, help="PPO discount (default 0.99, the protocol's)")
    p.add_argument("--init", choices=("constant", "per-budget", "plan"), default="constant")
    p.add_argument("--distill-episodes", type=int, default=2)
    p.add_argument("--seed", type=int, default=None, help="training seed (default: the entry's adversary seed)")
    p.add_argument("--critic-warmup", type=int, default=0, help="PPO updates that train the critic only")
    p.add_argument("--select-per-budget", type=int, default=0, metavar="EPISODES",
                   help="then re-select the checkpoints per budget on this many training episodes per budget "
                        "(a copy of the run folder; train.adversary.add_selection(per_budget=True))")
    p.add_argument("--log-std-init", type=float, default=None,
                   help="the adversary policy's initial log σ (default: train.adversary.POLICY_DEFAULTS, -1.9)")
    p.add_argument("--budgets", type=float, nargs="+", default=None,
                   help="train (one adversary for these budgets: unconditioned if one) and evaluate only these "
                        "budgets of the entry's grid (default: the whole grid, as the protocol)")
    p.add_argument("--timesteps", type=int, default=None, help="PPO steps (default: the entry's, the protocol's)")
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    from robust_rl.agents import load_agent
    from robust_rl.attacks.learned import LearnedAttack
    from robust_rl.eval.evaluate import evaluate
    from robust_rl.stats import bootstrap_ci
    from robust_rl.train.adversary import train_adversary

    entry = json.loads(Path(args.entry).read_text())
    env_id, tm = entry["env"], entry["threat_model"]
    out = (Path(args.out) if args.out else
           ROOT / "results" / f"attacks-{env_id}" / {"constant": "learned-gamma", "plan": "learned-distill",
                                                       "per-budget": "learned-per-budget"}[args.init]
           / f"{entry['name']}.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    done = json.loads(out.read_text()) if out.is_file() else {}
    steps = int(args.timesteps or entry_steps(args.entry))
    key = f"{args.gamma:g}" + (f"/{steps}" if args.timesteps else "") + (
        f"/plan{args.distill_episodes}" if args.init == "plan" else "/per-budget" if args.init == "per-budget"
        else "") + (
        "/B=" + ",".join(f"{b:g}" for b in args.budgets) if args.budgets else "") + (
        f"/logstd{args.log_std_init:g}" if args.log_std_init is not None else "") + (
        f"/seed{args.seed}" if args.seed is not None else "") + (
        f"/warmup{args.critic_warmup}" if args.critic_warmup else "") + (
        f"/spb{args.select_per_budget}" if args.select_per_budget else "")
    if key in done and all(len(r["returns"]) == args.episodes for r in done[key]["budgets"].values()):
        print(f"gamma {key}: done")
        return 0
    victim = load_agent(args.agent)
    adv = entry["adversary"]
    cells = [c for c in entry["budgets"] if not args.budgets or any(abs(c["budget"] - b) < 1e-12 for b in args.budgets)]
    if args.budgets and len(cells) != len(args.budgets):
        p.error(f"--budgets {args.budgets} are not all in the entry's grid {[c['budget'] for c in entry['budgets']]}")
    budgets = [c["budget"] for c in cells]
    work = ROOT / "runs" / "learned-gamma" / (f"{entry['name']}-g{args.gamma:g}-{steps}" + (
        f"-plan{args.distill_episodes}" if args.init == "plan" else "-per-budget" if args.init == "per-budget"
        else "") + (
        "-B" + "_".join(f"{b:g}" for b in budgets) if args.budgets else "") + (
        f"-logstd{args.log_std_init:g}" if args.log_std_init is not None else "") + (
        f"-seed{args.seed}" if args.seed is not None else "") + (
        f"-warmup{args.critic_warmup}" if args.critic_warmup else ""))
    t0, c0 = time.perf_counter(), time.process_time()
    finished = work / "card.json"
    if finished.is_file() and json.loads(finished.read_text()).get("selection"):
        card = json.loads(finished.read_text())  # trained (and selected) already: evaluate it (resume)
        train = {"cpu_s": card["training"]["cpu_s"] + card["selection"]["cpu_s"],
                 "wall_s": card["training"]["wall_s"] + card["selection"]["wall_s"], "resumed": True}
    else:
        train_adversary(victim, env_id, budgets=tuple(budgets), horizon=tm["horizon"], spatial=tm["spatial"],
                        temporal=tm["temporal"], timesteps=steps,
                        seed=int(adv.get("seed", 0)) if args.seed is None else args.seed,
                        out=work, ppo_kwargs={"gamma": args.gamma}, victim_name=entry["name"], init=args.init,
                        distill_episodes=args.distill_episodes, critic_warmup=args.critic_warmup,
                        policy_kwargs=None if args.log_std_init is None else {"log_std_init": args.log_std_init})
        train = {"cpu_s": time.process_time() - c0, "wall_s": time.perf_counter() - t0}
    if args.select_per_budget:  # a copy of the trained folder, re-selected per budget
        import shutil

        from robust_rl.train.adversary import add_selection

        spb = work.with_name(f"{work.name}-spb{args.select_per_budget}")
        if not (spb / "card.json").is_file() or "per_budget" not in json.loads(
                (spb / "card.json").read_text()).get("selection", {}):
            shutil.rmtree(spb, ignore_errors=True)
            shutil.copytree(work, spb)
            c1 = time.process_time()
            add_selection(spb, victim, episodes=args.select_per_budget, per_budget=True,
                          seed=int(adv.get("seed", 0)) if args.seed is None else args.seed)
            train["reselect_cpu_s"] = time.process_time() - c1
        work = spb
    card = json.loads((work / "card.json").read_text())
    train["selection"] = card.get("selection", {}).get("chosen")
    if "per_budget" in card.get("selection", {}):
        train["per_budget_selection"] = {k: v["chosen"] for k, v in card["selection"]["per_budget"].items()}
    if card["training"].get("distill"):
        train["distill"] = card["training"]["distill"]
    row = {"gamma": args.gamma, "timesteps": steps, "init": args.init, "train": train, "budgets": {}}
    for cell in cells:
        B = cell["budget"]
        attack = LearnedAttack(adversary=str(work), budget=B, horizon=tm["horizon"], spatial_p=tm["spatial"],
                               temporal_p=tm["temporal"], env_id=env_id)
        res = evaluate(victim, env_id, attack, episodes=args.episodes, seed=0)
        seeds = [r["seed"] for r in res.records]
        assert seeds == entry["seeds"]["attack"][: args.episodes], "not the entry's attack seeds"
        R = np.array([r["return"] for r in res.records])
        b = {"returns": R.tolist(), "mean": float(R.mean()), "vs": {}}
        for ref in ("learned", "universal", "plan", "las", "mas"):
            if ref not in cell["attacks"]:
                continue
            other = np.array(cell["attacks"][ref]["returns"][: args.episodes])
            lo, hi = bootstrap_ci(R - other, np.mean, n_boot=5000, seed=0)
            b["vs"][ref] = {"mean": float(other.mean()), "diff": float((R - other).mean()), "ci95": [lo, hi]}
        row["budgets"][f"{B:g}"] = b
        print(f"gamma {key} B={B:g}: learned {R.mean():.1f}; " + "; ".join(
            f"{k} {v['mean']:.1f} ({v['diff']:+.1f} [{v['ci95'][0]:+.1f}, {v['ci95'][1]:+.1f}])"
            for k, v in b["vs"].items()), flush=True)
    if len(cells) == len(entry["budgets"]):  # the entry's worst case with this adversary added, per seed
        from robust_rl.leaderboard.protocol import robust_auc

        worst = [np.minimum(np.array(c["worst"]["returns"][: args.episodes]),
                            row["budgets"][f"{c['budget']:g}"]["returns"]) for c in cells]
        row["worst_with_this"] = {
            "per_budget_mean": {f"{c['budget']:g}": float(w.mean()) for c, w in zip(cells, worst)},
            "entry_per_budget_mean": {f"{c['budget']:g}": float(np.mean(c["worst"]["returns"][: args.episodes]))
                                      for c in cells},
            "robust_auc": robust_auc(env_id, worst), "entry_robust_auc": entry["robust_auc"],
            "seeds_won": {f"{c['budget']:g}": int((w < np.array(c["worst"]["returns"][: args.episodes])).sum())
                          for c, w in zip(cells, worst)}}
        print(f"worst case with this adversary: robust AUC {row['worst_with_this']['robust_auc']['mean']:.3f} "
              f"(entry {entry['robust_auc']['mean']:.3f})", flush=True)
    done = json.loads(out.read_text()) if out.is_file() else {}  # re-read: other runs may have written meanwhile
    done[key] = row
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(done, indent=1, default=float))
    os.replace(tmp, out)
    return 0


def entry_steps(path) -> int:
    return int(json.loads(Path(path).read_text())["adversary"]["timesteps"])


if __name__ == "__main__":
    raise SystemExit(main())
