# Hardened PPO by domain randomisation of actuator offsets (issue 10): every attacked episode draws one constant
# δ (random direction, norm U(0, 1) x B/sqrt(H)) and holds it to the episode's end (RandomAttack(hold=True)).
# Why: a universal perturbation is a constant δ, and the learned adversary is in effect a budget-indexed
# constant (results/adversaries/README.md); at B = 3 (the top of the LunarLander grid, action-l2l2-h5) these
# draws span the constant δ of every grid budget. A stationary training distribution, no co-evolving adversary.
# Variant of train/ppo-bias.yaml with gamma 0.99 (was 0.999): does a shorter horizon teach ending a hopeless flight?
# Reproduce:  robust-rl train results/hardened-atlab-lunarlander/ppo-bias-g099.yaml --env LunarLanderContinuous-v3 --seed S --out runs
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
  adversary:
    attack: random
    hold: true
    radius: uniform
    threat: action-l2l2-h5
    budget: 3.0
    prob: 0.5
    curriculum_steps: 100000
    eval_freq: 1000000000
