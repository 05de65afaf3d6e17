"""Learners of our own, as SB3 algorithms: NAF with double-Q targets ("DDQN" for continuous actions)."""

from robust_rl.algos.naf import NAF
from robust_rl.algos.naf_policy import NAFPolicy

__all__ = ["NAF", "NAFPolicy"]
