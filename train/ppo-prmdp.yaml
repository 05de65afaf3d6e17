# PR-MDP hardening (Tessler et al., ICML 2019): fine-tune the zoo PPO agent while, at every step of every
# episode, with probability alpha the adversary's action replaces the agent's (attacks/pr-mdp.yaml, the
# evaluator's own PRMDPAttack in the loop: robust_rl/train/adversarial.py).
# alpha = 0.02, the middle of the PR-MDP track's Hopper grid [0.005, 0.01, 0.02, 0.05, 0.1].
# Adversary: the threat's universal a_bar, the worst constant takeover action (box centre, axis ends, corners)
# against the current agent on 2 fit episodes (fit seeds disjoint from the robust evaluation's), fitted at
# training start and refitted every 50k steps so it follows the agent (20 refits over the run). Tessler et al.'s
# adversary is a learned a_bar policy trained alongside the agent; the a_bar trainer here trains against a frozen
# agent (the leaderboard's), so the refitted constant is the strongest adversary in the loop. The uniform a_bar
# (attack: random) is the cheaper alternative.
# Optimiser settings are train/ppo-curve.yaml's (the hardening fine-tunes of the same zoo agent).
# Reproduce:  robust-rl train train/ppo-prmdp.yaml --env Hopper-v5 --seed S --out runs --tensorboard runs/tb
# (Walker2d-v5 and HalfCheetah-v5: the blocks at the end)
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
    threat: pr-mdp
    attack: universal
    budget: 0.02
    prob: 1.0
    refit_freq: 50000
    eval_freq: 1000000000

# Walker2d: the same recipe from zoo:ppo-Walker2d-v5, alpha = 0.02 (the middle of its PR-MDP grid, which is
# Hopper's). Reproduce:  robust-rl train train/ppo-prmdp.yaml --env Walker2d-v5 --seed S --out runs
Walker2d-v5:
  init_from: zoo:ppo-Walker2d-v5
  normalize: {norm_obs: true, norm_reward: true, gamma: 0.99}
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
    threat: pr-mdp
    attack: universal
    budget: 0.02
    prob: 1.0
    refit_freq: 50000
    eval_freq: 1000000000

# HalfCheetah: fine-tune zoo:ppo-HalfCheetah-v5 with the zoo recipe's discount, GAE, clip, entropy and value
# coefficients, but 8 envs and the batch above (the zoo recipe's 20 epochs of 64-sample batches on one env take
# about 10 s per 1k steps: the zoo card's 4949 s for 500k), and a learning rate near the zoo's 2.06e-5.
# alpha = 0.02, the middle of attacks/pr-mdp.yaml's HalfCheetah grid: there the worst constant a_bar takes the
# zoo agent from 6012 to 1100 (robust-rl attack --agent zoo:ppo-HalfCheetah-v5 --threat pr-mdp --attack
# universal --budget 0.02 --episodes 3).
# Reproduce:  robust-rl train train/ppo-prmdp.yaml --env HalfCheetah-v5 --seed S --out runs
HalfCheetah-v5:
  init_from: zoo:ppo-HalfCheetah-v5
  normalize: {norm_obs: true, norm_reward: true, gamma: 0.98}
  n_timesteps: 1000000
  n_envs: 8
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  gamma: 0.98
  gae_lambda: 0.92
  learning_rate: 3.0e-5
  clip_range: 0.1
  ent_coef: 0.000401762
  vf_coef: 0.58096
  max_grad_norm: 0.8
  adversary:
    threat: pr-mdp
    attack: universal
    budget: 0.02
    prob: 1.0
    refit_freq: 50000
    eval_freq: 1000000000
