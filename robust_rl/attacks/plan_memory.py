"""The planning attack's memory across real steps: each row's stored best plan, when to replan, its warm start."""

from __future__ import annotations

import numpy as np


class PlanMemory:
    """Per row (parallel episode): the best plan of its last planning step — its δ's for that step and the ones
    after it, (n, d) — and the episode step at which it was made.

    A row plans anew (``due``) when it has no plan, when its plan is ``replan_every`` real steps old, or when the
    plan's steps are used up; in between it executes the stored δ of the step (``stored``). The next plan starts
    from the stored one with the executed steps removed (``shifted``, the receding-horizon warm start)."""

    def __init__(self, replan_every: int = 1):
        self.replan_every = int(replan_every)
        self.reset(0)

    def reset(self, n_envs: int) -> None:
        self.plans: list[np.ndarray | None] = [None] * int(n_envs)
        self.made = np.zeros(int(n_envs), dtype=np.int64)  # episode step at which each row's plan was made

    def clear(self, rows: np.ndarray) -> None:
        """Rows whose episode (re)starts: no plan."""
        for r in rows:
            self.plans[int(r)] = None

    def store(self, rows: np.ndarray, t: np.ndarray, plans: np.ndarray, lengths: np.ndarray) -> None:
        """Keep row i's first ``lengths[i]`` steps of ``plans[i]``, made at episode step ``t[i]``."""
        for i, r in enumerate(rows):
            self.plans[int(r)] = plans[i, :lengths[i]].copy()
        self.made[rows] = t

    def due(self, rows: np.ndarray, t: np.ndarray, ahead: int = 0) -> np.ndarray:
        """Per row: whether the step ``ahead`` real steps after episode step ``t`` plans anew rather than executing
        the stored plan."""
        due = np.ones(len(rows), dtype=bool)
        for i, r in enumerate(rows):
            prev = self.plans[int(r)]
            if prev is not None:
                age = int(t[i] - self.made[r]) + ahead
                due[i] = age >= self.replan_every or age >= prev.shape[0]
        return due

    def stored(self, rows: np.ndarray, t: np.ndarray) -> np.ndarray:
        """(m, d): the stored plans' δ's for episode step ``t`` (rows that are not due)."""
        return np.stack([self.plans[int(r)][int(t[i] - self.made[r])] for i, r in enumerate(rows)])

    def live(self, rows: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Per row: whether its stored plan still has steps at episode step ``t``."""
        return np.array([self.plans[int(r)] is not None and self.plans[int(r)].shape[0] > int(t[i] - self.made[r])
                         for i, r in enumerate(rows)])

    def shifted(self, rows: np.ndarray, t: np.ndarray, default: np.ndarray, L: int, period: int) -> np.ndarray:
        """(m, L, d): each row's stored plan from episode step ``t`` on, continued with period ``period`` up to L
        steps (``extend_cyclic``); ``default``'s row where a row has no plan left."""
        shifted = default.copy()
        for i, r in enumerate(rows):
            prev = self.plans[int(r)]
            age = int(t[i] - self.made[r])  # real steps since it was made (1 when replanning each step)
            if prev is not None and prev.shape[0] > age:
                shifted[i] = extend_cyclic(prev[age:], L, period)
        return shifted


def extend_cyclic(plan: np.ndarray, L: int, period: int) -> np.ndarray:
    """plan (n, d) -> (L, d): truncated, or continued with period ``period`` (x_k = x_{k − period})."""
    if plan.shape[0] >= L:
        return plan[:L].copy()
    out = np.zeros((L, plan.shape[1]))
    out[:plan.shape[0]] = plan
    for k in range(plan.shape[0], L):
        out[k] = out[k - period] if k >= period else 0.0
    return out
