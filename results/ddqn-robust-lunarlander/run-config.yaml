algo: ddqn
env_id: LunarLanderContinuous-v3
seed: 0
n_timesteps: 60000
recipe_file: train/ddqn-robust.yaml
hyperparameters:
  policy: MlpPolicy
  eval_freq: 20000
  eval_episodes: 10
  checkpoint_freq: 25000
  init_from: zoo:ddqn-LunarLanderContinuous-v3
  n_timesteps: 150000
  learning_starts: 5000
  learning_rate: 0.0003
  exploration_std: 0.1
  robust_eps: 0.45
  robust_weight: 0.5
  adversary:
    attack: random
    budget: 0.45
    spatial: l2
    prob: 0.5
    curriculum_steps: 50000
    curriculum_start: 0.25
    eval_freq: 50000
    eval_episodes: 10
    best_metric: mean
    eval_attacks:
    - name: las
      attack: las
      budget: 1.0
      horizon: 5
      spatial: l2
      temporal: l2
    - name: random
      attack: random
      budget: 0.45
      spatial: l2
init_from: null
