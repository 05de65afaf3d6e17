# NAF ("DDQN for continuous actions", Gu et al. 2016) recipes, keyed by env id; robust_rl.agents.naf.NAF.
# Train:  robust-rl train train/ddqn.yaml --env <ENV_ID> --seed 0 --out runs
# Keys other than the runner's own (n_timesteps, n_envs, normalize, eval_*, checkpoint_freq, ...) are NAF
# constructor arguments. Exploration noise is in scaled action units (the action box is mapped to [-1, 1]).
default:
  policy: MlpPolicy
  eval_freq: 20000
  eval_episodes: 10
  checkpoint_freq: 100000
  gamma: 0.99
  learning_rate: 1.0e-3
  batch_size: 256
  buffer_size: 1000000
  learning_starts: 10000
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  loss: huber
  max_grad_norm: 10.0
  exploration_std: 0.1
  # foreach Adam: same update, about 20% less optimizer overhead per gradient step on CPU
  policy_kwargs: {net_arch: [256, 256], activation_fn: relu, optimizer_kwargs: {foreach: true}}

Pendulum-v1:
  n_timesteps: 20000
  eval_freq: 2000
  learning_starts: 1000
  buffer_size: 200000
  exploration_std: 0.3
  loss: mse

# Tuned on CPU (1 torch thread, shared 2-core machine, ~90-140 steps/s, 300k steps in 35-40 min):
# final model, 100 deterministic episodes: seed 1 -> 262.8, seed 0 -> 207.0 (>= 200 from ~80-120k steps on).
LunarLanderContinuous-v3:
  n_timesteps: 300000
  learning_rate: {schedule: linear, initial: 1.0e-3, final: 1.0e-4}
  exploration_std: 0.2
  exploration_final_std: 0.05
  exploration_fraction: 0.5

# Untuned starting point (TD3 zoo-like settings); NAF's unimodal advantage is a poor fit for walking gaits.
BipedalWalker-v3:
  n_timesteps: 1000000
  eval_freq: 50000
  gamma: 0.98
  buffer_size: 300000
  exploration_std: 0.1
  policy_kwargs: {net_arch: [400, 300], activation_fn: relu, optimizer_kwargs: {foreach: true}}
