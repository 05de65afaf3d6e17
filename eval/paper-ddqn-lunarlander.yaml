# The paper's grid for the NAF double-Q ("DDQN") agent on LunarLanderContinuous-v3. Its surrogate is Q(s, a) (autograd;
# set attack_options.grad_mode: fd for the paper's sampling-based gradient).
name: paper-ddqn-lunarlander
agents: [zoo:ddqn-LunarLanderContinuous-v3]
attacks: [none, random, mas, las]
spatial: [l1, l2]
temporal: [l1, l2]
budgets: [3, 4, 5]
horizons: [5, 10]
step_budget: B/H
episodes: 10
seed: 0
trace: [las]
