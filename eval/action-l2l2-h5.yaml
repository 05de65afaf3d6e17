# The main track's budget grids (attacks/action-l2l2-h5.yaml) for the six zoo agents of the strength table, with
# the attacks a sweep can run: nominal, random and MAS at the per-step cap that fits every window
# (b = B / sqrt(5)), and LAS(B, 5). Universal, plan and learned need a fit or an adversary per agent and budget:
# benchmarks/attack_strength.py runs them (results/attacks-<env>/).
# Run:  robust-rl sweep eval/action-l2l2-h5.yaml --out runs/action-l2l2-h5 --workers 2 && robust-rl report runs/action-l2l2-h5
name: action-l2l2-h5
description: Zoo agents on the action-l2l2-h5 track's per-env budget grids (random, MAS, LAS).
threat: action-l2l2-h5
agents:
  - zoo:ppo-Hopper-v5
  - zoo:ppo-Walker2d-v5
  - zoo:ppo-HalfCheetah-v5
  - zoo:ppo-BipedalWalker-v3
  - zoo:ppo-LunarLanderContinuous-v3
  - zoo:ddqn-LunarLanderContinuous-v3
attacks: [none, random, mas, las]
episodes: 10
seed: 0
attack_options: {steps: 25, step_size: 3.0}
trace: false
