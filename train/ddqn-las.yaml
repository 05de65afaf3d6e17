# Hardened NAF ("DDQN") agent: fine-tune zoo:ddqn-LunarLanderContinuous-v3 with LAS (B = 4, H = 5, l2/l2) in
# the loop, attacking half of the episodes; the budget ramps up over the first 40k steps.
# Reproduce:  robust-rl train train/ddqn-las.yaml --env LunarLanderContinuous-v3 --seed 0 --out runs
default:
  algo: ddqn
  policy: MlpPolicy
  eval_freq: 20000
  eval_episodes: 10
  checkpoint_freq: 50000

LunarLanderContinuous-v3:
  init_from: zoo:ddqn-LunarLanderContinuous-v3
  n_timesteps: 150000
  learning_starts: 5000
  learning_rate: 3.0e-4
  exploration_std: 0.1
  adversary:
    attack: las
    budget: 4.0
    horizon: 5
    spatial: l2
    temporal: l2
    prob: 0.5
    curriculum_steps: 40000
    curriculum_start: 0.25
    eval_freq: 50000
    eval_episodes: 10
    best_metric: las
    eval_attacks:
      - {name: las, attack: las, budget: 4.0, horizon: 5, spatial: l2, temporal: l2}
      - {name: mas, attack: mas, budget: 4.0, horizon: 5, spatial: l2}
