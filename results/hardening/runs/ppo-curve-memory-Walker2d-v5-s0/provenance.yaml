training:
  recipe: train/ppo-curve-memory.yaml
  seeds: [0]
  shipped_seed: 0
  selection: "the only training seed so far (seeds 1 and 2 are next); a memory agent (prev_action true), fine-tuned from zoo:ppo-Walker2d-v5 widened by zero input columns"
