algo: ddqn
env_id: LunarLanderContinuous-v3
seed: 0
n_timesteps: 60000
recipe_file: results/ddqn-robust-lunarlander/ablation-target-w0.25-r0.2.yaml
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
  robust_eps: 0.2
  robust_weight: 0.25
init_from: null
