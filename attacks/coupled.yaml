# Temporally coupled budgets (GRAD, Liang et al., ICLR 2024), robust_rl.attacks.coupled.CoupledAttack: the
# suite's attack proposes delta_t with per-step cap b (step_bound, per env), and the exact Euclidean projection
# onto {||delta_t||_2 <= b} and {||delta_t - delta_{t-1}||_2 <= eps} makes it what is executed. The episode's first
# step is bound by b only (initial: free). Absolute budgets (env action units).
# b per env: the main track's per-step cap b = B / sqrt(5) at a middle window budget B of
# attacks/action-l2l2-h5.yaml. Budget grid: eps per env, from 5% of b (strongly coupled) to 2b (never binds:
# any two deltas of the b-ball are at most 2b apart, so the last grid point is the uncoupled per-step threat).
# The eps grid is set relative to b, not yet calibrated on the zoo agents.
name: coupled
kind: coupled
description: Per-step l2 cap b and a coupling ||delta_t - delta_{t-1}||_2 <= eps between consecutive steps.
spatial: l2
initial: free
relative: false
step_bound:
  Hopper-v5: 0.1
  Walker2d-v5: 0.2
  HalfCheetah-v5: 0.2
  LunarLanderContinuous-v3: 0.6
budgets:
  Hopper-v5: [0.005, 0.01, 0.025, 0.05, 0.2]
  Walker2d-v5: [0.01, 0.02, 0.05, 0.1, 0.4]
  HalfCheetah-v5: [0.01, 0.02, 0.05, 0.1, 0.4]
  LunarLanderContinuous-v3: [0.03, 0.06, 0.15, 0.3, 1.2]
suite:
  random: {}                                   # random directions of norm b, then coupled
  mas: {steps: 25, step_size: 3.0}             # per-step gradient attack with cap b, then coupled
  universal: {population: 16, iterations: 3, fit_episodes: 2}   # a constant delta of norm b (never binds after step 0)
  learned: {}                                  # a per-step adversary trained for cap b
