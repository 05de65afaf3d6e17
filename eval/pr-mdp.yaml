# The PR-MDP kind (attacks/pr-mdp.yaml) over its per-env alpha grids for the zoo PPO agents: nominal, the uniform
# takeover action (random) and the worst constant one (universal, fitted inside each cell on fit episodes
# disjoint from the evaluation's: 1 + 2d + 2^d candidates x 2 episodes). One cell per attack and alpha.
# Run:  robust-rl sweep eval/pr-mdp.yaml --out runs/pr-mdp --workers 2
name: pr-mdp
description: Zoo PPO agents under PR-MDP takeover (random and universal a_bar) over the threat's alpha grids.
threat: pr-mdp
agents:
  - zoo:ppo-Hopper-v5
  - zoo:ppo-Walker2d-v5
  - zoo:ppo-HalfCheetah-v5
  - zoo:ppo-LunarLanderContinuous-v3
attacks: [none, random, universal]
episodes: 10
seed: 0
trace: false
