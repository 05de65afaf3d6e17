"""Per-step cost of the learned adversary relative to a nominal step (target ≤ 1.5×), in one interleaved run.

    python benchmarks/learned_cost.py                                   # Hopper-v5, zoo PPO, untrained adversary
    python benchmarks/learned_cost.py --adversary results/adversaries/ppo-Hopper-v5 \
        --json benchmarks/results/learned_cost.json

The evaluator's inner loop, timed directly: a nominal step is ``victim.act`` on the batch + ``env.step`` of
every env; a learned step adds ``attack.perturb`` (adversary observation, numpy actor forward, the base's
projection and charge) and ``apply``. Chunks of ``--chunk`` steps of each alternate for ``--repeats`` rounds
on the same envs (reset on termination; the order alternates from round to round), and the median per-step time
over rounds is reported, both wall and this process's CPU time (MuJoCo runs in-process, so CPU time is the
robust number on a loaded machine); also the median over rounds of each round's learned/nominal CPU ratio, and
the "same states" ratio T / (T − attack) of the learned chunks, the attack's own CPU time (``perturb`` +
``apply``) timed inside them.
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
    """(wall, CPU) us per env step over ``steps`` steps, and the CPU us per env step spent in the attack
    (``perturb`` + ``apply``)."""
    space = envs[0].action_space
    low, high = space.low.astype(np.float64), space.high.astype(np.float64)
    rows = np.arange(len(envs))
    in_attack = 0.0
    w, c = time.perf_counter(), time.process_time()
    for _ in range(steps):
        batch = np.stack(obs)
        actions = victim.act(batch)
        if attack is not None:
            a0 = time.process_time()
            actions = apply(actions, attack.perturb(victim, batch, actions, rows=rows), low, high)
            in_attack += time.process_time() - a0
        for i, env in enumerate(envs):
            o, _r, term, trunc, _ = env.step(actions[i].astype(space.dtype))
            if term or trunc:
                o, _ = env.reset()
                if attack is not None:
                    attack.episode_start(np.array([i]))
            obs[i] = o
    n = steps * len(envs)
    return (time.perf_counter() - w) / n * 1e6, (time.process_time() - c) / n * 1e6, in_attack / n * 1e6


def main() -> None:
    from robust_rl.envs import make_env

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="Hopper-v5")
    p.add_argument("--agent", default=None, help="default zoo:ppo-<env>")
    p.add_argument("--adversary", default=None)
    p.add_argument("--budget", type=float, default=0.1, help="window budget (small: the victim survives longer)")
    p.add_argument("--chunk", type=int, default=100)
    p.add_argument("--repeats", type=int, default=21)
    p.add_argument("--json", default=None)
    p.add_argument("--note", default=None, help="stored in the JSON, e.g. the commit measured")
    p.add_argument("--baseline", default=None, help="a JSON this script wrote for other code (e.g. before a change), "
                   "run just before on the same machine: embedded under 'baseline' for comparison")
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
        per = {"nominal": {"wall": [], "cpu": []}, "learned": {"wall": [], "cpu": [], "attack_cpu": []}}
        _loop(victim, envs, obs, attack, 20)  # warm-up
        for rnd in range(args.repeats):  # the order alternates, so that a drift in load favours neither
            order = (("nominal", None), ("learned", attack))
            for key, att in order if rnd % 2 == 0 else order[::-1]:
                wall, cpu, in_attack = _loop(victim, envs, obs, att, args.chunk)
                per[key]["wall"].append(wall)
                per[key]["cpu"].append(cpu)
                if att is not None:
                    per[key]["attack_cpu"].append(in_attack)
        for env in envs:
            env.close()
        med = {k: {m: statistics.median(v) for m, v in d.items()} for k, d in per.items()}
        paired = [lc / nc for lc, nc in zip(per["learned"]["cpu"], per["nominal"]["cpu"])]
        same = [lc / (lc - ac) for lc, ac in zip(per["learned"]["cpu"], per["learned"]["attack_cpu"])]
        res = {"us_per_env_step": med, "samples_us": per,
               "ratio_wall": med["learned"]["wall"] / med["nominal"]["wall"],
               "ratio_cpu": med["learned"]["cpu"] / med["nominal"]["cpu"],
               "ratio_cpu_paired_median": statistics.median(paired),
               "ratio_cpu_same_states": statistics.median(same)}
        out[f"envs_{n}"] = res
        print(f"{args.env} x{n}: nominal {med['nominal']['cpu']:.0f} us/step cpu, learned {med['learned']['cpu']:.0f}"
              f" (attack {med['learned']['attack_cpu']:.0f}) -> {res['ratio_cpu']:.2f}x cpu, {res['ratio_wall']:.2f}x"
              f" wall; paired rounds {res['ratio_cpu_paired_median']:.2f}x cpu; same states"
              f" {res['ratio_cpu_same_states']:.2f}x cpu", flush=True)
    out["load_average_after"] = os.getloadavg()
    out["note"] = args.note
    if args.baseline:
        base = json.loads(Path(args.baseline).read_text())
        out["baseline"] = {"note": base.get("note"), "load_average_before": base.get("load_average_before"),
                           "load_average_after": base.get("load_average_after"),
                           **{k: {m: v[m] for m in v if m != "samples_us"} for k, v in base.items()
                              if k.startswith("envs_")}}
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(args.json).with_suffix(".tmp")
        tmp.write_text(json.dumps(out, indent=1))
        tmp.replace(args.json)


if __name__ == "__main__":
    main()
