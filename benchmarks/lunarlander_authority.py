"""Can any policy resist LunarLander's universal perturbation at B >= 1.5? Actuator authority, measured.

LunarLanderContinuous fires a side engine only when |a₁| > 0.5 (a₁ ∈ [-1, 1]), the main engine only when
a₀ > 0. A constant δ with lateral component c executes clip(a₁ + c): for c > 0.5 the engine on the side
opposite to c can never fire, whatever the agent commands (a₁ + c ≥ c − 1 > −0.5). Under the threat model
(ℓ2/ℓ2, H = 5) a constant δ may have ‖δ‖₂ = B/√5: 0.67 at B = 1.5, 0.89 at B = 2, 1.34 at B = 3. The universal
perturbations fitted against the vanilla PPO agent use that room (B = 1.5: a lateral bias of 0.65).

This script runs, on the same episode seeds, the constant δ of each fitted pattern (the ``universal`` cells of
``results/attacks-LunarLanderContinuous-v3``) against three policies built on the agent:

- ``agent``: the agent as it is (the attacked return of the table);
- ``oracle_cancel``: an oracle that knows δ and commands clip(π(s) − δ), so that the executed action is π(s)
  wherever the box allows it (it cannot where the authority is gone);
- ``oracle_main_only``: an oracle that keeps the side engines off (commands −δ₁, executed 0) and flies on the
  agent's main-engine command.

If the oracles, which know δ, do no better than the agent, the loss comes from the actuator limits, not from
the policy: hardening cannot remove it at that budget. Output: JSON (``--json``, atomic) and a table.

    python benchmarks/lunarlander_authority.py --episodes 20 --json benchmarks/results/lunarlander_authority.json
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

from robust_rl.agents import load_agent
from robust_rl.eval.evaluate import episode_seeds

ENV = "LunarLanderContinuous-v3"
CELLS = Path("results/attacks-LunarLanderContinuous-v3/cells")


def constant_delta(agent_name: str, budget: float, horizon: int = 5) -> np.ndarray:
    """The executed constant δ of the fitted universal cell (period-1 pattern, window budget B)."""
    label = f"{budget:g}"
    cell = json.loads((CELLS / f"{agent_name}__universal__B{label}.json").read_text())
    attack = cell["config"]["attack"]
    pattern = np.asarray(attack["pattern"], dtype=np.float64)
    if pattern.shape[0] != 1 or attack["temporal"] != "l2" or attack["horizon"] != horizon:
        raise ValueError(f"{cell}: expected a constant (period-1) l2/l2 pattern at H={horizon}")
    unit = pattern[0] / (np.linalg.norm(pattern[0]) * math.sqrt(horizon))  # window norm 1
    return float(budget) * unit


def rollout(victim, delta: np.ndarray, policy: str, seed: int) -> float:
    env = gym.make(ENV)
    obs, _ = env.reset(seed=seed)
    total, done = 0.0, False
    while not done:
        a = victim.act(obs[None, :].astype(np.float32), deterministic=True)[0].astype(np.float64)
        if policy == "oracle_cancel":
            a = np.clip(a - delta, -1.0, 1.0)
        elif policy == "oracle_main_only":
            a = np.array([a[0], np.clip(-delta[1], -1.0, 1.0)])
        obs, r, term, trunc, _ = env.step(np.clip(a + delta, -1.0, 1.0).astype(np.float32))
        total += float(r)
        done = term or trunc
    env.close()
    return total


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agent", default="zoo:ppo-LunarLanderContinuous-v3")
    ap.add_argument("--budgets", nargs="+", type=float, default=[1.0, 1.5, 2.0, 3.0])
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1, help="episode seeds: episode_seeds(seed, episodes); the "
                    "default 1 differs from the cells' fit (disjoint) and evaluation (0) seeds")
    ap.add_argument("--json", default="benchmarks/results/lunarlander_authority.json")
    args = ap.parse_args()
    victim = load_agent(args.agent, env_id=ENV)
    name = args.agent[4:] if args.agent.startswith("zoo:") else Path(args.agent).stem
    seeds = episode_seeds(args.seed, args.episodes)
    out = {"agent": args.agent, "episodes": args.episodes, "episode_seed": args.seed, "rows": []}
    t0 = time.time()
    nominal = [rollout(victim, np.zeros(2), "agent", s) for s in seeds]
    out["nominal"] = float(np.mean(nominal))
    print(f"nominal {out['nominal']:.1f}")
    for b in args.budgets:
        delta = constant_delta(name, b)
        row = {"budget": b, "delta": delta.tolist(), "lateral_authority_lost": bool(abs(delta[1]) > 0.5),
               "main_always_on": bool(delta[0] > 1.0)}
        for policy in ("agent", "oracle_cancel", "oracle_main_only"):
            rets = [rollout(victim, delta, policy, s) for s in seeds]
            row[policy] = {"mean": float(np.mean(rets)), "returns": rets}
        out["rows"].append(row)
        print(f"B={b:g} δ=({delta[0]:+.2f}, {delta[1]:+.2f}) agent {row['agent']['mean']:.1f}  oracle_cancel "
              f"{row['oracle_cancel']['mean']:.1f}  oracle_main_only {row['oracle_main_only']['mean']:.1f}")
    out["wall_s"] = round(time.time() - t0, 1)
    out["load_avg"] = os.getloadavg()
    tmp = Path(args.json).with_suffix(".tmp")
    tmp.write_text(json.dumps(out, indent=1))
    os.replace(tmp, args.json)


if __name__ == "__main__":
    main()
