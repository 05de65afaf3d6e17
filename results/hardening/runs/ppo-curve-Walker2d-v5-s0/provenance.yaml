training:
  recipe: train/ppo-curve.yaml
  seeds: [0, 1]
  shipped_seed: 0
  selection: every training seed is submitted as its own entry (seed 1 was still training when seed 0 was submitted; seed 2 is next); the hardening comparison reads the median one by floored robust AUC (robust_rl.leaderboard.compare.median_entry)
