# Hardened PPO, second recipe (issue 10): ATLA-style alternation (robust_rl/train/alternating.py) over the
# whole budget grid, with random constant biases in the population.
# Why: on LunarLander the attacks that break the first ATLA agent (train/ppo-atla.yaml) are constant δ's —
# the universal perturbation (a lateral-engine bias at B = 1.5, main engine held on at B = 3) and the learned
# adversary, which is in effect a budget-indexed constant. A constant δ of norm <= B / sqrt(H) is an actuator
# offset the agent can cancel by commanding the opposite (inside the box), so the population draws one per
# episode ('bias': a random direction, radius U(0, 1) x the per-step cap), beside the learned adversary, its
# snapshots, a universal perturbation refitted on full episodes every phase, and per-step random noise.
# B = 3 is the top of the LunarLander grid (0.5 ... 3): every member fits the windows of B, and the bias and
# the budget-conditioned adversary cover the budgets below it. LAS is left out (weight 0): in-loop LAS on
# LunarLander rolls out in its env server and costs about 16x a step.
# Reproduce:  robust-rl train train/ppo-atla-bias.yaml --env <ENV_ID> --seed S --out runs --tensorboard runs/tb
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
  gamma: 0.999
  n_epochs: 4
  ent_coef: 0.01
  learning_rate: 1.0e-4
  adversary:
    attack: learned
    threat: action-l2l2-h5
    budget: 3.0
    prob: 0.6
    eval_freq: 1000000000
    atla:
      agent_rollouts: 4
      adversary_iterations: 2
      adversary_n_envs: 2
      adversary_n_steps: 512
      ramp_frac: 0.5
      prob_start: 0.1
      budget_start: 0.25
      weights: {learned: 0.3, snapshots: 0.1, universal: 0.2, las: 0.0, random: 0.05, bias: 0.35}
      universal: {population: 8, iterations: 2, fit_episodes: 1, fit_max_steps: null}
      bias: {radius: uniform}

# B = 0.5: the Walker2d grid's third budget (0.1 ... 1.0), where the default learned adversary brought the first
# ATLA walker (train/ppo-atla.yaml, B = 0.25) down to 378 (results/hardened-atla-walker2d/ATLA.md).
Walker2d-v5:
  init_from: zoo:ppo-Walker2d-v5
  normalize: {norm_obs: true, norm_reward: true, gamma: 0.99}
  n_timesteps: 150000
  n_envs: 8
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: 1.0e-4
  clip_range: 0.2
  ent_coef: 0.001
  adversary:
    attack: learned
    threat: action-l2l2-h5
    budget: 0.5
    prob: 0.6
    eval_freq: 1000000000
    atla:
      agent_rollouts: 2
      adversary_iterations: 2
      adversary_n_envs: 2
      adversary_n_steps: 512
      ramp_frac: 0.5
      weights: {learned: 0.3, snapshots: 0.1, universal: 0.2, las: 0.05, random: 0.05, bias: 0.3}
      bias: {radius: uniform}
