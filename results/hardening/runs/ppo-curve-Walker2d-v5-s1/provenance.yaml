training:
  recipe: train/ppo-curve.yaml
  seeds: [0, 1]
  shipped_seed: 1
  selection: every training seed is submitted as its own entry (seed 2 is not trained yet); the hardening comparison reads the median one by floored robust AUC (robust_rl.leaderboard.compare.median_entry)
