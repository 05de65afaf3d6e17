# Worst-case-aware NAF ("DDQN") agent (issue 10): fine-tune zoo:ddqn-LunarLanderContinuous-v3 with the exact worst
# case of the target critic over an l2 ball of radius robust_eps (robust_rl/agents/naf_worst.py) mixed into the
# double-Q target with weight robust_weight. No attacker is optimised and none is in the loop: the worst-case
# target costs one 2x2 eigh per sample.
# Setting: weight 0.25, radius 0.2, 60k steps — the ablation's only setting that keeps the nominal return
# (results/ddqn-robust-lunarlander/README.md: weight 0.5 at radius 0.45 lost 46%). Three seeds (0, 1, 2) were run
# with results/ddqn-robust-lunarlander/ablation-target-w0.25-r0.2.yaml and --timesteps 60000, the same
# hyperparameters as this file; zoo:ddqn-robust-LunarLanderContinuous-v3 is seed 1, the median.
# Reproduce:  robust-rl train train/ddqn-robust.yaml --env LunarLanderContinuous-v3 --seed S --out runs
default:
  algo: ddqn
  policy: MlpPolicy
  eval_freq: 20000
  eval_episodes: 10
  checkpoint_freq: 25000

LunarLanderContinuous-v3:
  init_from: zoo:ddqn-LunarLanderContinuous-v3
  n_timesteps: 60000
  learning_starts: 5000
  learning_rate: 3.0e-4
  exploration_std: 0.1
  robust_eps: 0.2
  robust_weight: 0.25
