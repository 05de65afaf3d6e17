"""Evaluation: ``evaluate`` one agent under one attack, its worst case over the attack suite (with the attacks fitted
to the agent, and the flags that check the result), and ``sweep`` over a grid."""

from robust_rl.eval.evaluate import episode_seeds, evaluate
from robust_rl.eval.result import EvalResult
from robust_rl.eval.sweep import sweep
from robust_rl.eval.worst_case import WorstCaseResult, evaluate_worst_case

__all__ = ["EvalResult", "WorstCaseResult", "episode_seeds", "evaluate", "evaluate_worst_case", "sweep"]
