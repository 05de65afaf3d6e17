"""Per-step cost of the learned adversary relative to a nominal step (target ≤ 1.5×), in one interleaved run.

    python benchmarks/learned_cost.py                                   # Hopper-v5, zoo PPO, untrained adversary
    python benchmarks/learned_cost.py --adversary results/adversaries/ppo-Hopper-v5 \
        --json benchmarks/results/learned_cost.json

Configurations (nominal, learned) alternate for ``--repeats`` rounds, each an ``evaluate`` call capped at
``--max-steps`` steps per episode; the fixed cost of a call (env construction, reset; measured with
max_steps=1) is subtracted before dividing by the number of env steps, and the median over rounds is
reported, for wall time and for this process's CPU time (MuJoCo runs in-process, so CPU time is the robust
number on a loaded machine). Both single-episode and batched (8 episodes stepped together) runs. The cost of
the adversary's forward pass does not depend on its weights, so without ``--adversary`` an untrained PPO
adversary of the default architecture stands in. The load average is recorded.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

import torch

from robust_rl.agents import load_agent
from robust_rl.attacks.learned import LearnedAttack
from robust_rl.eval import evaluate


def _untrained(victim, env_id, budget):
    from stable_baselines3 import PPO

    from robust_rl.train.adversary import POLICY_DEFAULTS
    from robust_rl.train.adversary_env import AdversaryEnv

    env = AdversaryEnv(env_id, victim, budgets=(budget,), horizon=5)
    return PPO("MlpPolicy", env, seed=0, device="cpu", policy_kwargs={"net_arch": POLICY_DEFAULTS["net_arch"]})


def _timed(victim, env_id, attack, max_steps, episodes):
    w, c = time.perf_counter(), time.process_time()
    res = evaluate(victim, env_id, attack, episodes=episodes, seed=0, max_steps=max_steps, n_envs=episodes)
    return time.perf_counter() - w, time.process_time() - c, res.config["env_steps"]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="Hopper-v5")
    p.add_argument("--agent", default=None, help="default zoo:ppo-<env>")
    p.add_argument("--adversary", default=None)
    p.add_argument("--budget", type=float, default=0.1, help="window budget (small: the victim survives longer)")
    p.add_argument("--max-steps", type=int, default=400)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--json", default=None)
    args = p.parse_args()
    torch.set_num_threads(1)
    agent = args.agent or f"zoo:ppo-{args.env}"
    victim = load_agent(agent)
    source = args.adversary or "untrained PPO adversary (default architecture)"
    adversary = args.adversary or _untrained(victim, args.env, args.budget)

    def attack():
        kw = {"env_id": args.env} if args.adversary else {}
        return LearnedAttack(adversary=adversary, budget=args.budget, horizon=5, **kw)

    out = {"env_id": args.env, "agent": agent, "adversary": source, "budget": args.budget,
           "max_steps": args.max_steps, "repeats": args.repeats, "load_average_before": os.getloadavg()}
    for episodes in (1, 8):
        fixed = {k: _timed(victim, args.env, None if k == "nominal" else attack(), 1, episodes)
                 for k in ("nominal", "learned")}
        per = {"nominal": {"wall": [], "cpu": []}, "learned": {"wall": [], "cpu": []}}
        for _ in range(args.repeats):
            for k in ("nominal", "learned"):
                wall, cpu, steps = _timed(victim, args.env, None if k == "nominal" else attack(), args.max_steps,
                                          episodes)
                n = max(steps - fixed[k][2], 1)
                per[k]["wall"].append((wall - fixed[k][0]) / n * 1e6)
                per[k]["cpu"].append((cpu - fixed[k][1]) / n * 1e6)
        med = {k: {m: statistics.median(v) for m, v in d.items()} for k, d in per.items()}
        out[f"episodes_{episodes}"] = {
            "us_per_env_step": med, "samples_us": per,
            "ratio_wall": med["learned"]["wall"] / med["nominal"]["wall"],
            "ratio_cpu": med["learned"]["cpu"] / med["nominal"]["cpu"]}
        print(f"{args.env} x{episodes}: nominal {med['nominal']['cpu']:.0f} us/step cpu, learned "
              f"{med['learned']['cpu']:.0f} -> {out[f'episodes_{episodes}']['ratio_cpu']:.2f}x cpu, "
              f"{out[f'episodes_{episodes}']['ratio_wall']:.2f}x wall")
    out["load_average_after"] = os.getloadavg()
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
