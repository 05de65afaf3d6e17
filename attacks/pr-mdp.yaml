# PR-MDP, probabilistic action robustness (Tessler et al., ICML 2019): at each step, with probability alpha,
# the adversary's action a_bar replaces the agent's; otherwise the agent's action is executed unchanged.
# (Not the NR-MDP mix (1 - alpha) a + alpha a_bar, which one widely used suite's "PR-MDP" wrapper computes:
# that kind is attacks/nr-mdp.yaml.) The takeover coin is drawn per step from a seeded generator per episode
# row (robust_rl.attacks.takeover.PRMDPAttack); the executed action is a_bar itself on takeover steps.
# Budget grid: alpha per env, from "barely hurts" to "destroys" on the zoo PPO agents under uniform a_bar
# (4 episodes, seed 0; clean / first / last grid point): Hopper 3510 / 3038 / 660, Walker2d 4892 / 3921 / 493,
# HalfCheetah 6034 / 4843 / 638, LunarLander 254 / 258 / 99 (LunarLander shrugs off rare takeovers).
# Parameters: alpha (the grid); the adversary's a_bar source, per suite attack.
name: pr-mdp
kind: pr-mdp
description: PR-MDP takeover, with probability alpha per step the adversary's action replaces the agent's.
budgets:
  Hopper-v5: [0.005, 0.01, 0.02, 0.05, 0.1]
  Walker2d-v5: [0.005, 0.01, 0.02, 0.05, 0.1]
  HalfCheetah-v5: [0.005, 0.01, 0.02, 0.05, 0.1]
  LunarLanderContinuous-v3: [0.1, 0.2, 0.3, 0.5]
suite:
  random: {}                                   # a_bar uniform in the action box
  universal: {fit_episodes: 2}                 # the worst constant a_bar: centre, axis ends, box corners
  learned: {units: unit}                       # a trained a_bar policy (SB3's [-1, 1] outputs mapped to the box)
