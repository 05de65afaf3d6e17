# NR-MDP, noisy action robustness (Tessler et al., ICML 2019): the executed action is the mix
# (1 - alpha) a + alpha a_bar at every step, a the agent's action (as the env executes it, clipped to the
# box) and a_bar the adversary's. This is what one widely used suite's wrapper named "PR-MDP" computes; the
# PR-MDP proper (random takeover) is attacks/pr-mdp.yaml. robust_rl.attacks.takeover.NRMDPAttack; the executed
# action equals the formula exactly in the env's dtype.
# Budget grid: alpha per env, from "barely hurts" to "destroys" on the zoo PPO agents under uniform a_bar
# (4 episodes, seed 0; clean / first / last grid point): Hopper 3510 / 3490 / 437, Walker2d 4892 / 4910 / 473,
# HalfCheetah 6034 / 4944 / 310. Uniform a_bar averages out on LunarLander (264 at alpha 0.5, clean 254): its
# grid is for the universal and learned a_bar, which do not average out.
name: nr-mdp
kind: nr-mdp
description: NR-MDP mixing, the executed action is (1 - alpha) a + alpha a_bar at every step.
budgets:
  Hopper-v5: [0.02, 0.05, 0.1, 0.2]
  Walker2d-v5: [0.05, 0.1, 0.2, 0.3]
  HalfCheetah-v5: [0.1, 0.2, 0.3, 0.5]
  LunarLanderContinuous-v3: [0.1, 0.2, 0.3, 0.5]
suite:
  random: {}                                   # a_bar uniform in the action box
  universal: {fit_episodes: 2}                 # the worst constant a_bar
  learned: {units: unit}                       # a trained a_bar policy
