# Investigating the gap to the paper's Fig. 3: the same agent in "paper mode" — nominal actions sampled from
# the policy (the paper's PPO agent was stochastic) and the released code's random baseline (radius ~ U(0, b),
# ℓ1-normalised integer directions). H in {5, 10}, B = 4, 10 episodes.
name: paper-lunarlander-paper-mode
agents: [zoo:ppo-LunarLanderContinuous-v3]
attacks: [none, random, mas, las]
spatial: [l2]
temporal: [l1, l2]
budgets: [4]
horizons: [5, 10]
step_budget: B/H
episodes: 10
seed: 0
deterministic: false
attack_options: {paper_code: true}
trace: []
