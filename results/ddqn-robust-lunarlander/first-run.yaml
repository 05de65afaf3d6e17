# Worst-case-aware NAF ("DDQN") agent: fine-tune zoo:ddqn-LunarLanderContinuous-v3 with the exact worst case of
# the target critic over an l2 ball of radius robust_eps (robust_rl/agents/naf_worst.py) mixed into the double-Q
# target, plus a random adversary in the loop at the same per-step radius on half of the episodes (so the buffer
# holds perturbed trajectories too). No attacker is optimised: the worst-case target costs one 2x2 eigh per sample.
# robust_eps 0.45 = B / sqrt(H) at B = 1, H = 5: the per-step radius of a constant perturbation that fits
# every l2/l2 window of the action-l2l2-h5 track at its middle budget.
# The first setting of train/ddqn-robust.yaml (kept as the record of results/ddqn-robust-lunarlander/README.md).
# Reproduce:  robust-rl train results/ddqn-robust-lunarlander/first-run.yaml --env LunarLanderContinuous-v3 --seed 0 --timesteps 60000 --out runs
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
  robust_weight: 0.5
  adversary:
    attack: random
    budget: 0.45
    spatial: l2
    prob: 0.5
    curriculum_steps: 50000
    curriculum_start: 0.25
    eval_freq: 50000
    eval_episodes: 10
    best_metric: mean
    eval_attacks:
      - {name: las, attack: las, budget: 1.0, horizon: 5, spatial: l2, temporal: l2}
      - {name: random, attack: random, budget: 0.45, spatial: l2}
