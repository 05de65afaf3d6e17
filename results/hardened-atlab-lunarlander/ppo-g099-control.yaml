# Control for ppo-bias-g099.yaml: the same fine-tune (gamma 0.99) with NO adversary. Is the B = 3 gain gamma's or the offsets'?
# Reproduce:  robust-rl train results/hardened-atlab-lunarlander/ppo-g099-control.yaml --env LunarLanderContinuous-v3 --seed S --out runs
default:
  algo: ppo
  policy: MlpPolicy
  eval_freq: 50000
  eval_episodes: 5
  checkpoint_freq: 16384

LunarLanderContinuous-v3:
  init_from: zoo:ppo-LunarLanderContinuous-v3
  n_timesteps: 300000
  n_envs: 8
  n_steps: 512
  batch_size: 64
  gae_lambda: 0.98
  gamma: 0.99
  n_epochs: 4
  ent_coef: 0.01
  learning_rate: 1.0e-4
