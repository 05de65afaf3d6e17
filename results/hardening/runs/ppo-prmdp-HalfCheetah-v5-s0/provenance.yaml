training:
  recipe: train/ppo-prmdp.yaml
  seeds: [0, 1, 2]
  shipped_seed: 0
  selection: "one of the recipe's three training seeds, each submitted; the median seed is chosen from their main-track entries' floored AUC; fine-tuned from zoo:ppo-HalfCheetah-v5 under PR-MDP takeover at alpha 0.02 against the refitted universal a-bar"
