# The main track as protocols 1-3 ran it (the threat file before protocol 4 changed its grids and suite): older
# entries are checked against this copy (robust_rl.leaderboard.validate.known_threat(name, version)). Frozen.
# The main track: l2 across action dimensions, l2 across the steps of a window, H = 5, absolute budgets
# (env action units). Every attack of a worst case is held to it: per window of 5 steps, the l2 norm of the
# per-step l2 norms of delta is at most B. Random and MAS get the per-step cap that fits every window,
# b = B / sqrt(5) (step_budget: window).
# Budget grids: 4-6 budgets per env spanning "barely hurts" to "destroys" on the zoo agents, the same for
# every agent of an env (how they were chosen: results/attacks-<env>/README.md).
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
  Walker2d-v5: [0.1, 0.25, 0.5, 1.0]
  HalfCheetah-v5: [0.1, 0.25, 0.5, 1.0]
  BipedalWalker-v3: [0.5, 1.0, 2.0, 4.0]
  LunarLanderContinuous-v3: [0.5, 1.0, 1.5, 2.0, 3.0]
suite:
  random: {}
  mas: {steps: 25, step_size: 3.0}
  las: {steps: 25, step_size: 3.0}
  universal: {period: 1, population: 16, iterations: 3, fit_episodes: 2}   # full episodes in the fit
  # plan at its defaults (4 candidates, 1 round, tail 30): on zoo PPO Hopper at B = 0.5, 8 candidates x 2 rounds
  # scored the same at 2.4x the cost (benchmarks/results/plan_strength_hopper.json); plan was 95% of a Hopper
  # entry's cost at 8 x 2 (benchmarks/results/leaderboard_cost_hopper.json)
  plan: {candidates: 4, iterations: 1}
  learned: {}
