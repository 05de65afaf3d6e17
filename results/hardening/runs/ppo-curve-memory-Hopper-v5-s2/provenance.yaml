training:
  recipe: train/ppo-curve-memory.yaml
  seeds: [0, 1, 2]
  shipped_seed: 2
  selection: "one of the recipe's three training seeds, each submitted; the median seed is chosen from their entries' floored AUC; a memory agent (prev_action true), fine-tuned from zoo:ppo-Hopper-v5 widened by zero input columns"
