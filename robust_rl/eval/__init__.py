"""Evaluation: ``evaluate`` one agent under one attack; ``sweep`` over a grid; statistics; figures; reports; videos."""

from robust_rl.eval.evaluate import episode_seeds, evaluate
from robust_rl.eval.result import EvalResult
from robust_rl.eval.sweep import sweep
from robust_rl.eval.worst_case import WorstCaseResult, evaluate_worst_case

__all__ = ["EvalResult", "WorstCaseResult", "episode_seeds", "evaluate", "evaluate_worst_case", "record_attack_video",
           "sweep"]


def __getattr__(name):  # the video machinery (and its optional imageio) is imported only when asked for
    if name == "record_attack_video":
        from robust_rl.eval.video import record_attack_video

        return record_attack_video
    raise AttributeError(name)
