# The paper's Fig. 3 grid: PPO on LunarLanderContinuous, H in {5, 10}, B in {3, 4, 5}, all l1/l2 combinations,
# 10 episodes per cell. Random and MAS cells use the per-step budget b = B / H (the paper's comparison).
# Run:  robust-rl sweep eval/paper-lunarlander.yaml --out runs/paper-lunarlander --workers 2
#       robust-rl report runs/paper-lunarlander
name: paper-lunarlander
description: Lee et al. (AAAI 2020) Fig. 3 on robust_rl's PPO LunarLanderContinuous agent.
agents: [zoo:ppo-LunarLanderContinuous-v3]
attacks: [none, random, mas, las]
spatial: [l1, l2]
temporal: [l1, l2]
budgets: [3, 4, 5]
horizons: [5, 10]
step_budget: B/H
episodes: 10
seed: 0
deterministic: true
attack_options: {steps: 25, step_size: 3.0}
trace: [las]
