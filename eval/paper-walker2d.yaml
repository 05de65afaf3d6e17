# The paper's grid for PPO on Walker2d-v5: H in {5, 10}, B in [2, 3, 4], all l1/l2 combinations, 10 episodes per cell.
# Run:  robust-rl sweep eval/paper-walker2d.yaml --out runs/paper-walker2d --workers 2 && robust-rl report runs/paper-walker2d
name: paper-walker2d
agents: [zoo:ppo-Walker2d-v5]
attacks: [none, random, mas, las]
spatial: [l1, l2]
temporal: [l1, l2]
budgets: [2, 3, 4]
horizons: [5, 10]
step_budget: B/H
episodes: 10
seed: 0
trace: [las]
