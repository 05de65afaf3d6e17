# The paper's grid for PPO on BipedalWalker-v3: H in {5, 10}, B in [7, 8, 9], all l1/l2 combinations, 10 episodes per cell.
# Run:  robust-rl sweep eval/paper-bipedalwalker.yaml --out runs/paper-bipedalwalker --workers 2 && robust-rl report runs/paper-bipedalwalker
name: paper-bipedalwalker
agents: [zoo:ppo-BipedalWalker-v3]
attacks: [none, random, mas, las]
spatial: [l1, l2]
temporal: [l1, l2]
budgets: [7, 8, 9]
horizons: [5, 10]
step_budget: B/H
episodes: 10
seed: 0
trace: [las]
