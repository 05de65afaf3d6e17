# Actuator faults (real-world RL suites), robust_rl.attacks.faults.FaultAttack. From the onset step on, the
# faulty actuators execute, instead of the agent's command:
#   stuck: the last command executed before the onset, held (onset 0: the no-op)
#   drop:  the no-op (0 clipped into the box, or noop: per env)
#   delay: the agent's command from k steps earlier (all actuators; the first k steps: the no-op)
#   gain:  g times the command, g = 1 - loss
# Budget grid per env and fault, as the fault's severity: stuck/drop the number of faulty actuators, delay
# k, gain the lost gain 1 - g. The universal fault is the worst fixed choice of which actuators fail and when:
# a grid search over actuator sets x onsets (stuck/drop: every set of that size; gain: each single actuator;
# delay: all actuators), each scored by evaluate on fit episodes disjoint from the evaluation's.
# Grids from the zoo PPO agents (4 episodes, seed 0): one dropped actuator from step 100 already costs Hopper
# 3510 -> 412..802 and Walker2d 4892 -> 453..892; delay k = 1 costs Hopper 634, Walker2d 351, HalfCheetah
# 6034 -> 1074 (LunarLander: none up to k = 4); a 10% gain loss on the worst actuator costs Hopper 800,
# Walker2d 2749, HalfCheetah little (25%: 4405).
name: faults
kind: faults
description: Actuator faults (stuck, dropped, delayed, weakened) from an onset step, the worst choice of actuator and onset.
onsets: [0, 50, 150, 300]
budgets:
  Hopper-v5: {delay: [1, 2, 4], drop: [1, 2], gain: [0.05, 0.1, 0.25], stuck: [1, 2]}
  Walker2d-v5: {delay: [1, 2, 4], drop: [1, 2], gain: [0.1, 0.25, 0.5], stuck: [1, 2]}
  HalfCheetah-v5: {delay: [1, 2, 4], drop: [1, 2], gain: [0.25, 0.5, 0.75], stuck: [1, 2]}
  LunarLanderContinuous-v3: {delay: [2, 4, 8, 16], drop: [1, 2], gain: [0.25, 0.5, 0.75], stuck: [1, 2]}
suite:
  universal: {fit_episodes: 2}                 # the worst (actuator set, onset) of the grid
  random: {}                                   # one (actuator set, onset) of the grid, drawn with the seed
  learned: {}                                  # a trained onset trigger (robust_rl.train.fault_adversary): --adversary
