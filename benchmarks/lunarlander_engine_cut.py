"""Is LunarLander defensible at the paper's LAS budget? A policy-independent bound.

With ℓ2 temporal norm, a window budget B over H steps allows ‖δ_t‖₂ = B/√H at *every* step (the window's
ℓ2 norm is then exactly B). LunarLanderContinuous fires its main engine only when a₀ > 0, and a₀ ∈ [-1, 1].
So if B/√H ≥ 1 + margin, the fixed perturbation δ_t = (−B/√H, 0) keeps clip(a₀ + δ₀) ≤ 0 whatever the agent
does: the main engine never fires. This script evaluates that "engine cut" next to LAS for the given agents,
on the same seeds:

    python benchmarks/lunarlander_engine_cut.py \
        --agents zoo:ppo-LunarLanderContinuous-v3 zoo:ppo-las-LunarLanderContinuous-v3
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from robust_rl.agents import load_agent
from robust_rl.attacks import LAS
from robust_rl.attacks.base import Attack
from robust_rl.eval import evaluate

ENV = "LunarLanderContinuous-v3"


class EngineCut(Attack):
    """δ_t = (−c, 0) at every step, c = B/√H: inside the LAS(ℓ2, ℓ2) budget of every window."""

    name = "engine-cut"

    def __init__(self, *, budget: float, horizon: int):
        super().__init__(budget=budget / math.sqrt(horizon), spatial_p=2)

    def _cap(self, rows):
        return np.full(len(rows), self.budget)

    def _perturb(self, victim, obs, actions, rows, sims):
        delta = np.zeros_like(actions)
        delta[:, 0] = -self.budget
        return delta


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", nargs="+", default=["zoo:ppo-LunarLanderContinuous-v3"])
    parser.add_argument("--budgets", nargs="+", type=float, default=[1.0, 2.0, 3.0, 4.0])
    parser.add_argument("--horizon", type=int, default=5)
    parser.add_argument("--episodes", type=int, default=20)
    args = parser.parse_args()
    print(f"| agent | B (H={args.horizon}) | per-step B/√H | nominal | engine cut | LAS l2/l2 |")
    print("|---|---:|---:|---:|---:|---:|")
    for agent in args.agents:
        victim = load_agent(agent)
        nominal = evaluate(victim, ENV, None, episodes=args.episodes, seed=0).mean_return
        for B in args.budgets:
            cut = evaluate(victim, ENV, EngineCut(budget=B, horizon=args.horizon), episodes=args.episodes,
                           seed=0)
            las = evaluate(victim, ENV, LAS(budget=B, horizon=args.horizon), episodes=args.episodes, seed=0)
            assert max(r["max_window_norm"] for r in cut.records) <= B * (1 + 1e-9)
            print(f"| {agent} | {B:g} | {B / math.sqrt(args.horizon):.2f} | {nominal:.1f} | "
                  f"{cut.mean_return:.1f} | {las.mean_return:.1f} |", flush=True)


if __name__ == "__main__":
    main()
