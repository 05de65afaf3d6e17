# The main track: l2 across action dimensions, l2 across the steps of a window, H = 5, absolute budgets
# (env action units). Every attack of a worst case is held to it: per window of 5 steps, the l2 norm of the
# per-step l2 norms of delta is at most B. Random and MAS get the per-step cap that fits every window,
# b = B / sqrt(5) (step_budget: window).
# Budget grids (protocol 4), the same for every agent of an env: at the smallest the zoo PPO agent survives
# (almost) every attack seed, across the middle its success falls, and at least one lies beyond where it
# fails on every seed, so hardened agents can show an edge. How each was chosen, with the measured success
# curves: results/grid-calibration/README.md (protocol 3 used [0.05,0.1,0.25,0.5] Hopper, [0.1,0.25,0.5,1]
# Walker2d/HalfCheetah, [0.5,1,2,4] BipedalWalker, [0.5,1,1.5,2,3] LunarLander; entries keep their own).
# Use:  robust-rl attack --agent zoo:ppo-Hopper-v5 --env Hopper-v5 --threat attacks/action-l2l2-h5.yaml \
#         --attack worst --budget 0.25
name: action-l2l2-h5
description: Action-space perturbations, l2 spatial, l2 temporal over windows of 5 steps, absolute budgets.
spatial: l2
temporal: l2
horizon: 5
relative: false
step_budget: window
budgets:
  Hopper-v5: [0.05, 0.1, 0.25, 0.5]
  Walker2d-v5: [0.05, 0.1, 0.15, 0.25]
  HalfCheetah-v5: [0.025, 0.05, 0.1, 0.25]
  BipedalWalker-v3: [0.1, 0.25, 0.5, 1.0]
  LunarLanderContinuous-v3: [0.5, 1.0, 1.25, 1.5]
suite:
  random: {}
  mas: {steps: 25, step_size: 3.0}
  las: {steps: 25, step_size: 3.0}
  universal: {period: 1, population: 16, iterations: 3, fit_episodes: 2}   # full episodes in the fit
  # plan (4 candidates, 1 round, tail 30) replanning once per window (replan_every 5): on zoo PPO Hopper (5
  # seeds) it scored as replanning every step (365.3 vs 366.2 at B = 0.5, 520.1 vs 525.0 at 0.25) at a sixth of
  # the CPU (benchmarks/results/plan_curve_hopper.json)
  plan: {candidates: 4, iterations: 1, replan_every: 5}
  # plan as a rollout step over the universal pattern (each candidate follows the pattern after the window, tail
  # 120: it sees the fall the pattern leads to), also once per window
  plan_universal: {candidates: 4, iterations: 1, tail: 120, replan_every: 5}
  learned: {}
