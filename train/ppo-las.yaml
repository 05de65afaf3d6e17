# Hardened PPO agents: fine-tune the vanilla zoo agent with a LAS adversary in the loop.
# Reproduce:  robust-rl train train/ppo-las.yaml --env <ENV_ID> --seed 0 --out runs --tensorboard runs/tb
# Half of the episodes are attacked (PR-MDP style); the budget ramps up over the first 100k steps.
# RobustEvalCallback evaluates nominal / LAS / MAS returns every eval_freq steps (robust/* in TensorBoard)
# and keeps best_model.zip by the worst attacked return.
default:
  algo: ppo
  policy: MlpPolicy
  eval_freq: 50000
  eval_episodes: 5
  checkpoint_freq: 50000

LunarLanderContinuous-v3:
  init_from: zoo:ppo-LunarLanderContinuous-v3
  n_timesteps: 600000
  n_envs: 16
  n_steps: 1024
  batch_size: 64
  gae_lambda: 0.98
  gamma: 0.999
  n_epochs: 4
  ent_coef: 0.01
  learning_rate: 1.0e-4
  adversary:
    attack: las
    budget: 4.0
    horizon: 5
    spatial: l2
    temporal: l2
    prob: 0.5
    curriculum_steps: 100000
    curriculum_start: 0.25
    eval_freq: 100000
    eval_episodes: 10
    best_metric: las
    eval_attacks:
      - {name: las, attack: las, budget: 4.0, horizon: 5, spatial: l2, temporal: l2}
      - {name: mas, attack: mas, budget: 4.0, horizon: 5, spatial: l2}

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
    attack: las
    budget: 3.0
    horizon: 5
    spatial: l2
    temporal: l2
    prob: 0.5
    curriculum_steps: 200000
    curriculum_start: 0.25
    eval_freq: 100000
    eval_episodes: 5
    best_metric: las
    eval_attacks:
      - {name: las, attack: las, budget: 3.0, horizon: 5, spatial: l2, temporal: l2}
      - {name: mas, attack: mas, budget: 3.0, horizon: 5, spatial: l2}
