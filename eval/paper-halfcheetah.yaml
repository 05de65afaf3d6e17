# The paper's grid for PPO on HalfCheetah-v5: H in {5, 10}, B in [2, 3, 4], all l1/l2 combinations, 10 episodes per cell.
# Run:  robust-rl sweep eval/paper-halfcheetah.yaml --out runs/paper-halfcheetah --workers 2 && robust-rl report runs/paper-halfcheetah
name: paper-halfcheetah
agents: [zoo:ppo-HalfCheetah-v5]
attacks: [none, random, mas, las]
spatial: [l1, l2]
temporal: [l1, l2]
budgets: [2, 3, 4]
horizons: [5, 10]
step_budget: B/H
episodes: 10
seed: 0
trace: [las]
