# Hardened PPO, second attempt: LAS at B = 2 (0.89 per step at most with l2 temporal), the largest budget at
# which a defence is conceivable on LunarLander. At the paper's B = 4 a fixed perturbation keeps the main engine
# off whatever the agent does (benchmarks/lunarlander_engine_cut.py), and fine-tuning against it (ppo-las.yaml)
# gave no measurable robustness. Reproduce:  robust-rl train train/ppo-las-b2.yaml --env LunarLanderContinuous-v3
default:
  algo: ppo
  policy: MlpPolicy
  eval_freq: 50000
  eval_episodes: 5
  checkpoint_freq: 50000

LunarLanderContinuous-v3:
  init_from: zoo:ppo-LunarLanderContinuous-v3
  n_timesteps: 400000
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
    budget: 2.0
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
      - {name: las, attack: las, budget: 2.0, horizon: 5, spatial: l2, temporal: l2}
      - {name: las4, attack: las, budget: 4.0, horizon: 5, spatial: l2, temporal: l2}
      - {name: mas, attack: mas, budget: 2.0, horizon: 5, spatial: l2}

