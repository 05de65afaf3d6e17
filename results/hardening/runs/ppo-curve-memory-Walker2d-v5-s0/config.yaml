algo: ppo
env_id: Walker2d-v5
seed: 0
n_timesteps: 1000000
recipe_file: train/ppo-curve-memory.yaml
hyperparameters:
  policy: MlpPolicy
  eval_freq: 50000
  eval_episodes: 5
  checkpoint_freq: 16384
  init_from: zoo:ppo-Walker2d-v5
  normalize:
    norm_obs: true
    norm_reward: true
    gamma: 0.99
  prev_action: true
  n_timesteps: 1000000
  n_envs: 8
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: 0.0001
  clip_range: 0.2
  ent_coef: 0.001
  vf_coef: 0.5
  max_grad_norm: 0.5
  adversary:
    attack: learned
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
      weights:
        learned: 0.3
        snapshots: 0.1
        universal: 0.2
        las: 0.1
        random: 0.05
        bias: 0.25
      bias:
        radius: uniform
    horizon: 5
    spatial: l2
    temporal: l2
init_from: null
