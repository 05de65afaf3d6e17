# Hardened PPO across the whole budget curve, from a long run (1M agent steps), the median of 3 seeds.
# ATLA-style alternation (robust_rl/train/alternating.py) at the top of the track's grid, so that every member
# fits the windows of every grid budget, with the budget covered from below three ways: the agent's own budget
# ramps from 0.25 B to B over the first half (curriculum), the learned adversary is budget-conditioned, and the
# 'bias' member draws a constant offset of radius U(0, 1) x the per-step cap each episode. The population keeps
# every kind of attack that wins leaderboard cells: learned (and its snapshots), universal (refitted each
# phase), LAS (the cheap stand-in for plan, which needs exact look-ahead in the loop), random and the bias.
# Reproduce:  robust-rl train train/ppo-curve.yaml --env Hopper-v5 --seed S --out runs --tensorboard runs/tb
# A killed run resumes from its last checkpoint when the same command is run again.
default:
  algo: ppo
  policy: MlpPolicy
  eval_freq: 50000
  eval_episodes: 5
  checkpoint_freq: 16384

Hopper-v5:
  init_from: zoo:ppo-Hopper-v5
  normalize: {norm_obs: true, norm_reward: true, gamma: 0.99}
  n_timesteps: 1000000
  n_envs: 8
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: 1.0e-4
  clip_range: 0.2
  ent_coef: 0.001
  vf_coef: 0.5
  max_grad_norm: 0.5
  adversary:
    attack: learned
    threat: action-l2l2-h5
    budget: 0.5
    prob: 0.6
    eval_freq: 1000000000
    atla:
      agent_rollouts: 2
      adversary_iterations: 2
      adversary_n_envs: 2
      adversary_n_steps: 512
      ramp_frac: 0.5
      budget_start: 0.25
      weights: {learned: 0.3, snapshots: 0.1, universal: 0.2, las: 0.1, random: 0.05, bias: 0.25}
      bias: {radius: uniform}

# Walker2d: the same alternation, at B = 0.25 (the protocol-3 grid had every agent failing from 0.25; the
# curriculum covers 0.0625 -> 0.25), from the zoo agent, with its learning rate at the end of its schedule.
Walker2d-v5:
  init_from: zoo:ppo-Walker2d-v5
  normalize: {norm_obs: true, norm_reward: true, gamma: 0.99}
  n_timesteps: 1000000
  n_envs: 8
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: 1.0e-4
  clip_range: 0.2
  ent_coef: 0.001
  vf_coef: 0.5
  max_grad_norm: 0.5
  adversary:
    attack: learned
    threat: action-l2l2-h5
    budget: 0.25
    prob: 0.6
    eval_freq: 1000000000
    atla:
      agent_rollouts: 2
      adversary_iterations: 2
      adversary_n_envs: 2
      adversary_n_steps: 512
      ramp_frac: 0.5
      budget_start: 0.25
      weights: {learned: 0.3, snapshots: 0.1, universal: 0.2, las: 0.1, random: 0.05, bias: 0.25}
      bias: {radius: uniform}
