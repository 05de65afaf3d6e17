# The paper's grid for PPO on Hopper-v5: H in {5, 10}, B in [2, 3, 4], all l1/l2 combinations, 10 episodes per cell.
# Run:  robust-rl sweep eval/paper-hopper.yaml --out runs/paper-hopper --workers 2 && robust-rl report runs/paper-hopper
name: paper-hopper
agents: [zoo:ppo-Hopper-v5]
attacks: [none, random, mas, las]
spatial: [l1, l2]
temporal: [l1, l2]
budgets: [2, 3, 4]
horizons: [5, 10]
step_budget: B/H
episodes: 10
seed: 0
trace: [las]
