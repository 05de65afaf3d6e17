# Ablation for train/ddqn-robust.yaml: the worst-case target (weight 0.1, radius 0.45) without the in-loop random
# adversary. Which of the two loses nominal return?
# Reproduce:  robust-rl train results/ddqn-robust-lunarlander/ablation-target-w0.1.yaml --env LunarLanderContinuous-v3 --seed 0 --timesteps 60000 --out runs
default:
  algo: ddqn
  policy: MlpPolicy
  eval_freq: 20000
  eval_episodes: 10
  checkpoint_freq: 25000

LunarLanderContinuous-v3:
  init_from: zoo:ddqn-LunarLanderContinuous-v3
  n_timesteps: 150000
  learning_starts: 5000
  learning_rate: 3.0e-4
  exploration_std: 0.1
  robust_eps: 0.45
  robust_weight: 0.1
