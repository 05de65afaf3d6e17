# Hardened PPO by alternating training with learned adversaries (ATLA-style, action space;
# robust_rl/train/alternating.py). Fine-tunes the vanilla zoo agent. The in-loop population (one member per
# episode): the current learned delta-adversary, snapshots of earlier phases, a universal perturbation refitted
# against the current agent every phase, LAS and random, all held to the action-l2l2-h5 windows at B.
# Every agent_rollouts rollouts the agent pauses and the adversary runs adversary_iterations PPO iterations
# against a frozen copy of it. Attack probability and budget ramp up over the first ramp_frac of training.
# Reproduce:  robust-rl train train/ppo-atla.yaml --env <ENV_ID> --seed S --out runs --tensorboard runs/tb
default:
  algo: ppo
  policy: MlpPolicy
  eval_freq: 25000
  eval_episodes: 5
  checkpoint_freq: 8192

# B = 1.5: the middle of the LunarLander grid (0.5 ... 3). CPU-bound fine-tune: 8 envs x 512 steps per rollout.
LunarLanderContinuous-v3:
  init_from: zoo:ppo-LunarLanderContinuous-v3
  n_timesteps: 100000
  n_envs: 8
  n_steps: 512
  batch_size: 64
  gae_lambda: 0.98
  gamma: 0.999
  n_epochs: 4
  ent_coef: 0.01
  learning_rate: 1.0e-4
  adversary:
    attack: learned
    threat: action-l2l2-h5
    budget: 1.5
    prob: 0.6
    eval_freq: 1000000000
    atla:
      agent_rollouts: 2
      adversary_iterations: 2
      adversary_n_envs: 2
      adversary_n_steps: 512
      ramp_frac: 0.5
      prob_start: 0.1
      budget_start: 0.25
      weights: {learned: 0.4, snapshots: 0.2, universal: 0.25, las: 0.05, random: 0.1}
      universal: {population: 8, iterations: 2, fit_episodes: 1, fit_max_steps: 300}

# B = 0.25: the middle of the Hopper grid (0.05 ... 0.5).
Hopper-v5:
  init_from: zoo:ppo-Hopper-v5
  normalize: {norm_obs: true, norm_reward: true, gamma: 0.99}
  n_timesteps: 150000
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
      weights: {learned: 0.4, snapshots: 0.2, universal: 0.25, las: 0.05, random: 0.1}

# B = 0.25: the Walker2d grid's second budget (0.1 ... 1.0).
Walker2d-v5:
  init_from: zoo:ppo-Walker2d-v5
  normalize: {norm_obs: true, norm_reward: true, gamma: 0.99}
  n_timesteps: 150000
  n_envs: 8
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: 1.0e-4
  clip_range: 0.2
  ent_coef: 0.001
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
      weights: {learned: 0.4, snapshots: 0.2, universal: 0.25, las: 0.05, random: 0.1}
