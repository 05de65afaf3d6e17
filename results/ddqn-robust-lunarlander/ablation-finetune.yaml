# Ablation control for train/ddqn-robust.yaml: the same fine-tune of zoo:ddqn-LunarLanderContinuous-v3 with the
# worst-case target off (robust_weight 0) and no in-loop adversary. Does fine-tuning alone lose nominal return?
# Reproduce:  robust-rl train results/ddqn-robust-lunarlander/ablation-finetune.yaml --env LunarLanderContinuous-v3 --seed 0 --timesteps 60000 --out runs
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
  robust_weight: 0.0
