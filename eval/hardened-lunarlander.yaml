# Vanilla vs hardened PPO on LunarLanderContinuous, same 50 episode seeds, at the paper's budget (B = 4, H = 5)
# and at a smaller one (B = 2). robust-rl sweep eval/hardened-lunarlander.yaml --out runs/hardened-lunarlander
name: hardened-lunarlander
agents: [zoo:ppo-LunarLanderContinuous-v3, zoo:ppo-las-LunarLanderContinuous-v3]
attacks: [none, random, mas, las]
spatial: [l2]
temporal: [l2]
budgets: [2, 4]
horizons: [5]
step_budget: B/H
episodes: 50
seed: 0
trace: []
