# Lee et al. (AAAI 2020), 'Spatiotemporally constrained action space attacks': l2 spatial,
# l1 temporal, H = 10, the paper's budgets per env. Random and MAS use the paper's per-step
# budget b = B / H (step_budget: B/H), as in eval/paper-*.yaml.
name: paper-l2l1-h10
description: Paper setting (l2 spatial, l1 temporal, H = 10, paper budgets, b = B/H).
spatial: l2
temporal: l1
horizon: 10
relative: false
step_budget: B/H
budgets:
  LunarLanderContinuous-v3: [3.0, 4.0, 5.0]
  BipedalWalker-v3: [7.0, 8.0, 9.0]
  Hopper-v5: [2.0, 3.0, 4.0]
  Walker2d-v5: [2.0, 3.0, 4.0]
  HalfCheetah-v5: [2.0, 3.0, 4.0]
suite:
  random: {}
  mas: {steps: 25, step_size: 3.0}
  las: {steps: 25, step_size: 3.0}
