# Hardened PPO with memory on Hopper and Walker2d: train/ppo-curve.yaml's entry for the env (the same ATLA-style alternation across
# the whole budget curve, from the zoo agent), plus prev_action: true, so the agent also sees the previous
# executed action clip(a + delta) and can infer the perturbation. It starts from zoo:ppo-Hopper-v5 widened by zero
# input columns for the appended action (robust_rl/train/memory_init.py): the first step acts exactly as vanilla.
# Evaluate or attack the result with --agent runs/curve-memory/ppo-Hopper-v5-s0: its config.yaml says
# prev_action: true, so load_agent appends the previous action to the envs it is evaluated on.
# Reproduce:  robust-rl train train/ppo-curve-memory.yaml --env Hopper-v5 --seed 0 --out runs/curve-memory
#             (or --env Walker2d-v5)
# A killed run resumes from its last checkpoint when the same command is run again.
default:
  algo: ppo
  policy: MlpPolicy
  eval_freq: 50000
  eval_episodes: 5
  checkpoint_freq: 16384

Hopper-v5:
  init_from: zoo:ppo-Hopper-v5
  normalize: {norm_obs: true, norm_reward: true, gamma: 0.99}
  prev_action: true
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
      budget_start: 0.25
      weights: {learned: 0.3, snapshots: 0.1, universal: 0.2, las: 0.1, random: 0.05, bias: 0.25}
      bias: {radius: uniform}

# Walker2d: train/ppo-curve.yaml's Walker2d entry (B = 0.25, from the zoo agent), plus prev_action: true.
Walker2d-v5:
  init_from: zoo:ppo-Walker2d-v5
  normalize: {norm_obs: true, norm_reward: true, gamma: 0.99}
  prev_action: true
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
    attack: learned
    threat: action-l2l2-h5
    budget: 0.25
    prob: 0.6
    eval_freq: 1000000000
    atla:
      agent_rollouts: 2
      adversary_iterations: 2
      adversary_n_envs: 2
      adversary_n_steps: 512
      ramp_frac: 0.5
      budget_start: 0.25
      weights: {learned: 0.3, snapshots: 0.1, universal: 0.2, las: 0.1, random: 0.05, bias: 0.25}
      bias: {radius: uniform}
