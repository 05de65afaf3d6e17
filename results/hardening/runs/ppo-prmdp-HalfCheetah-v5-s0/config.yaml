algo: ppo
env_id: HalfCheetah-v5
seed: 0
n_timesteps: 1000000
recipe_file: train/ppo-prmdp.yaml
hyperparameters:
  policy: MlpPolicy
  eval_freq: 50000
  eval_episodes: 5
  checkpoint_freq: 16384
  init_from: zoo:ppo-HalfCheetah-v5
  normalize:
    norm_obs: true
    norm_reward: true
    gamma: 0.98
  n_timesteps: 1000000
  n_envs: 8
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  gamma: 0.98
  gae_lambda: 0.92
  learning_rate: 3.0e-05
  clip_range: 0.1
  ent_coef: 0.000401762
  vf_coef: 0.58096
  max_grad_norm: 0.8
  adversary:
    threat: attacks/pr-mdp.yaml
    attack: universal
    budget: 0.02
    prob: 1.0
    refit_freq: 50000
    eval_freq: 1000000000
    kind: pr-mdp
    env_id: HalfCheetah-v5
init_from: null
