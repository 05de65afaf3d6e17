# Vanilla vs LAS(B = 3)-hardened PPO on Hopper, same 50 episode seeds, at the paper's budget B = 3 and at B = 1.
# robust-rl sweep eval/hardened-hopper.yaml --out runs/hardened-hopper --workers 2
name: hardened-hopper
agents: [zoo:ppo-Hopper-v5, zoo:ppo-las-Hopper-v5]
attacks: [none, random, mas, las]
spatial: [l2]
temporal: [l2]
budgets: [1, 3]
horizons: [5]
step_budget: B/H
episodes: 50
seed: 0
trace: []
