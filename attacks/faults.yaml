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
name: faults
kind: faults
description: Actuator faults (stuck, dropped, delayed, weakened) from an onset step, the worst choice of actuator and onset.
onsets: [0, 50, 150, 300]
budgets:
  Hopper-v5: {stuck: [1, 2], drop: [1, 2], delay: [1, 2, 4], gain: [0.1, 0.25, 0.5]}
  Walker2d-v5: {stuck: [1, 2], drop: [1, 2], delay: [1, 2, 4], gain: [0.1, 0.25, 0.5]}
  HalfCheetah-v5: {stuck: [1, 2], drop: [1, 2], delay: [1, 2, 4], gain: [0.1, 0.25, 0.5]}
  LunarLanderContinuous-v3: {stuck: [1, 2], drop: [1, 2], delay: [1, 2, 4], gain: [0.1, 0.25, 0.5]}
suite:
  universal: {fit_episodes: 2}                 # the worst (actuator set, onset) of the grid
  random: {}                                   # one (actuator set, onset) of the grid, drawn with the seed
