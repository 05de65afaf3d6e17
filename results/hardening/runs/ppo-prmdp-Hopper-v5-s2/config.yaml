algo: ppo
env_id: Hopper-v5
seed: 2
n_timesteps: 1000000
recipe_file: train/ppo-prmdp.yaml
hyperparameters:
  policy: MlpPolicy
  eval_freq: 50000
  eval_episodes: 5
  checkpoint_freq: 16384
  init_from: zoo:ppo-Hopper-v5
  normalize:
    norm_obs: true
    norm_reward: true
    gamma: 0.99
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
    threat: attacks/pr-mdp.yaml
    attack: universal
    budget: 0.02
    prob: 1.0
    refit_freq: 50000
    eval_freq: 1000000000
    kind: pr-mdp
    env_id: Hopper-v5
init_from: null
