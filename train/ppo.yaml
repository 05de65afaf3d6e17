# PPO recipes, keyed by env id (rl-baselines3-zoo's tuned hyperparameters, ported to the v3/v5 envs).
# Reproduce a zoo agent:  robust-rl train train/ppo.yaml --env <ENV_ID> --seed 0 --out runs
default:
  policy: MlpPolicy
  eval_freq: 50000
  eval_episodes: 5
  checkpoint_freq: 100000

LunarLanderContinuous-v3:
  n_timesteps: 1000000
  n_envs: 16
  n_steps: 1024
  batch_size: 64
  gae_lambda: 0.98
  gamma: 0.999
  n_epochs: 4
  ent_coef: 0.01

# (Constant hyperparameters: the zoo agent is the 2M-step checkpoint of a 5M-step run, i.e. this schedule.)
BipedalWalker-v3:
  normalize: true
  n_timesteps: 2000000
  n_envs: 32
  n_steps: 2048
  batch_size: 64
  gae_lambda: 0.95
  gamma: 0.999
  n_epochs: 10
  ent_coef: 0.0
  learning_rate: 3.0e-4
  clip_range: 0.18

# rl-zoo's tuned Hopper-v3 entry converged to standing still (return 989.9 = the healthy bonus, std 0.09) by
# 550k steps with seed 0 here, as reported in rl-baselines3-zoo issue #376 for all its seeds. This entry trades
# tuning for exploration: 8 envs, larger batches, tanh nets, a wider initial std and a small entropy bonus.
# (The zoo agent was cut at 1M steps of a 3M-step run; 1M steps with LR 3e-4 -> 2e-4 is that same schedule.)
Hopper-v5:
  normalize: {norm_obs: true, norm_reward: true, gamma: 0.99}
  n_timesteps: 1000000
  n_envs: 8
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: {schedule: linear, initial: 3.0e-4, final: 2.0e-4}
  clip_range: 0.2
  ent_coef: 0.001
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs:
    log_std_init: -0.5
    activation_fn: tanh
    net_arch: {pi: [256, 256], vf: [256, 256]}

# (Constant hyperparameters: the zoo agent is the 500k-step checkpoint of a 1M-step run, i.e. this schedule.)
HalfCheetah-v5:
  normalize: true
  n_timesteps: 500000
  n_envs: 1
  batch_size: 64
  n_steps: 512
  gamma: 0.98
  learning_rate: 2.0633e-05
  ent_coef: 0.000401762
  clip_range: 0.1
  n_epochs: 20
  gae_lambda: 0.92
  max_grad_norm: 0.8
  vf_coef: 0.58096
  policy_kwargs:
    log_std_init: -2
    ortho_init: false
    activation_fn: relu
    net_arch: {pi: [256, 256], vf: [256, 256]}

# Same style as Hopper-v5 above (rl-zoo's Walker2d-v3 entry runs 320 minibatch updates per 512 env steps,
# about 4x the compute per step of this one). The zoo agent is the 1M-step checkpoint of a 2M-step run; its LR
# went 3e-4 -> 1.5e-4 over those steps, which is this schedule.
Walker2d-v5:
  normalize: {norm_obs: true, norm_reward: true, gamma: 0.99}
  n_timesteps: 1000000
  n_envs: 8
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: {schedule: linear, initial: 3.0e-4, final: 1.5e-4}
  clip_range: 0.2
  ent_coef: 0.001
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs:
    log_std_init: -0.5
    activation_fn: tanh
    net_arch: {pi: [256, 256], vf: [256, 256]}
