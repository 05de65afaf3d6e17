"""Per-step cost of the learned adversary relative to a nominal step (target ≤ 1.5×), in one interleaved run.

    python benchmarks/learned_cost.py                                   # Hopper-v5, zoo PPO, untrained adversary
    python benchmarks/learned_cost.py --adversary results/adversaries/ppo-Hopper-v5 \
        --json benchmarks/results/learned_cost.json

The evaluator's inner loop, timed directly: a nominal step is ``victim.act`` on the batch + ``env.step`` of
every env; a learned step adds ``attack.perturb`` (adversary observation, numpy actor forward, the base's
projection and charge) and ``apply``. Chunks of ``--chunk`` steps of each alternate for ``--repeats`` rounds
on the same envs (reset on termination), and the median per-step time over rounds is reported, both wall and
this process's CPU time (MuJoCo runs in-process, so CPU time is the robust number on a loaded machine).
Single env and a batch of 8 (as ``evaluate`` runs episodes). Without ``--adversary`` an untrained PPO
adversary of the default architecture stands in (the forward pass costs the same). Load average recorded.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from robust_rl.agents import load_agent
from robust_rl.attacks.base import apply
from robust_rl.attacks.learned import LearnedAttack


def _untrained(victim, env_id, budget):
    from stable_baselines3 import PPO

    from robust_rl.train.adversary import POLICY_DEFAULTS
    from robust_rl.train.adversary_env import AdversaryEnv

    env = AdversaryEnv(env_id, victim, budgets=(budget,), horizon=5)
    return PPO("MlpPolicy", env, seed=0, device="cpu", policy_kwargs={"net_arch": POLICY_DEFAULTS["net_arch"]})


def _loop(victim, envs, obs, attack, steps):
    space = envs[0].action_space
    low, high = space.low.astype(np.float64), space.high.astype(np.float64)
    rows = np.arange(len(envs))
    w, c = time.perf_counter(), time.process_time()
    for _ in range(steps):
        batch = np.stack(obs)
        actions = victim.act(batch)
        if attack is not None:
            actions = apply(actions, attack.perturb(victim, batch, actions, rows=rows), low, high)
        for i, env in enumerate(envs):
            o, _r, term, trunc, _ = env.step(actions[i].astype(space.dtype))
            if term or trunc:
                o, _ = env.reset()
                if attack is not None:
                    attack.episode_start(np.array([i]))
            obs[i] = o
    return (time.perf_counter() - w) / (steps * len(envs)) * 1e6, (time.process_time() - c) / (steps * len(envs)) * 1e6


def main() -> None:
    from robust_rl.envs import make_env

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="Hopper-v5")
    p.add_argument("--agent", default=None, help="default zoo:ppo-<env>")
    p.add_argument("--adversary", default=None)
    p.add_argument("--budget", type=float, default=0.1, help="window budget (small: the victim survives longer)")
    p.add_argument("--chunk", type=int, default=300)
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--json", default=None)
    args = p.parse_args()
    torch.set_num_threads(1)
    agent = args.agent or f"zoo:ppo-{args.env}"
    victim = load_agent(agent)
    adversary = args.adversary or _untrained(victim, args.env, args.budget)
    out = {"env_id": args.env, "agent": agent, "budget": args.budget, "chunk": args.chunk, "repeats": args.repeats,
           "adversary": args.adversary or "untrained PPO adversary (default architecture)",
           "load_average_before": os.getloadavg()}
    for n in (1, 8):
        envs = [make_env(args.env) for _ in range(n)]
        obs = [env.reset(seed=i)[0] for i, env in enumerate(envs)]
        attack = LearnedAttack(adversary=adversary, budget=args.budget, horizon=5,
                               **({"env_id": args.env} if args.adversary else {}))
        attack.reset(n, envs[0].action_space)
        per = {"nominal": {"wall": [], "cpu": []}, "learned": {"wall": [], "cpu": []}}
        _loop(victim, envs, obs, attack, 20)  # warm-up
        for _ in range(args.repeats):
            for key, att in (("nominal", None), ("learned", attack)):
                wall, cpu = _loop(victim, envs, obs, att, args.chunk)
                per[key]["wall"].append(wall)
                per[key]["cpu"].append(cpu)
        for env in envs:
            env.close()
        med = {k: {m: statistics.median(v) for m, v in d.items()} for k, d in per.items()}
        res = {"us_per_env_step": med, "samples_us": per,
               "ratio_wall": med["learned"]["wall"] / med["nominal"]["wall"],
               "ratio_cpu": med["learned"]["cpu"] / med["nominal"]["cpu"]}
        out[f"envs_{n}"] = res
        print(f"{args.env} x{n}: nominal {med['nominal']['cpu']:.0f} us/step cpu, learned {med['learned']['cpu']:.0f}"
              f" -> {res['ratio_cpu']:.2f}x cpu, {res['ratio_wall']:.2f}x wall", flush=True)
    out["load_average_after"] = os.getloadavg()
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
