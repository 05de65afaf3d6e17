# make demo: a small version of the paper grid (H = 5, B in {4, 5}, l2 spatial, both temporal norms: B = 4 is
# the budget of the paper's Fig. 3, so 5 of its 7 cells are compared in the report),
# 5 episodes a cell, on the shipped PPO LunarLanderContinuous agent. A few minutes on 2 cores.
name: demo-lunarlander
description: Small demo grid on the zoo's PPO LunarLanderContinuous agent.
agents: [zoo:ppo-LunarLanderContinuous-v3]
attacks: [none, random, mas, las]
spatial: [l2]
temporal: [l1, l2]
budgets: [4, 5]
horizons: [5]
episodes: 5
seed: 0
trace: [las]
