training:
  recipe: train/ppo-curve.yaml
  seeds: [0, 1, 2]
  shipped_seed: 2
  selection: "every training seed is submitted as its own entry; the hardening comparison reads the median one by floored robust AUC (robust_rl.leaderboard.compare.median_entry)"
