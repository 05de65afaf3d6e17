# Vanilla vs LAS-hardened NAF ("DDQN") on LunarLanderContinuous, same 50 episode seeds, at the paper's budget
# (B = 4, H = 5) and at B = 2. robust-rl sweep eval/hardened-ddqn-lunarlander.yaml --out runs/hardened-ddqn-lunarlander
name: hardened-ddqn-lunarlander
agents: [zoo:ddqn-LunarLanderContinuous-v3, zoo:ddqn-las-LunarLanderContinuous-v3]
attacks: [none, random, mas, las]
spatial: [l2]
temporal: [l2]
budgets: [2, 4]
horizons: [5]
step_budget: B/H
episodes: 50
seed: 0
trace: []
