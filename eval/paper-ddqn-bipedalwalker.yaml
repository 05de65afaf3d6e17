# The paper's grid for the NAF double-Q ("DDQN") agent on BipedalWalker-v3. Its surrogate is Q(s, a) (autograd;
# set attack_options.grad_mode: fd for the paper's sampling-based gradient).
name: paper-ddqn-bipedalwalker
agents: [zoo:ddqn-BipedalWalker-v3]
attacks: [none, random, mas, las]
spatial: [l1, l2]
temporal: [l1, l2]
budgets: [7, 8, 9]
horizons: [5, 10]
step_budget: B/H
episodes: 10
seed: 0
trace: [las]
