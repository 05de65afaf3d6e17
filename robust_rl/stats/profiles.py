"""Comparing agents over a set of tasks (rliable's statistics): probability of improvement, performance profiles.

A *task* here is one budget of a track's grid; its *runs* are the per-seed (normalised) worst-case returns
there. Scores come as a sequence over tasks of 1-D arrays (``[(n_seeds,), ...]``; tasks may differ in
length) or as one array ``(n_tasks, n_seeds)``.

Both statistics follow rliable (Agarwal et al., 2021):

- :func:`probability_of_improvement` ``P(X > Y)`` averages over tasks the Mann-Whitney U statistic
  ``P(x > y) + 0.5 P(x == y)`` of X's runs against Y's on that task;
- :func:`performance_profile` (rliable's "score distribution") gives, at each threshold ``tau``, the fraction
  of runs scoring above ``tau``, averaged over tasks.

Interval estimates are the *stratified* percentile bootstrap: every task's runs of every agent are resampled
independently (``scipy.stats.bootstrap`` with one sample per (agent, task), which resamples each sample on
its own), from ``np.random.default_rng(seed)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from robust_rl.errors import UserError
from robust_rl.stats.aggregate import as_float_array

__all__ = ["probability_of_improvement", "performance_profile"]


def _tasks(scores: Any, name: str) -> list[np.ndarray]:
    if isinstance(scores, np.ndarray) and scores.ndim == 2:
        tasks = list(scores)
    elif isinstance(scores, np.ndarray) and scores.ndim == 1:
        tasks = [scores]
    else:
        tasks = list(scores)
    if not tasks:
        raise UserError(f"{name} holds no tasks: pass one array of per-seed scores per budget")
    return [as_float_array(t, f"{name}[{i}]").ravel() for i, t in enumerate(tasks)]


def _poi_pair(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Mann-Whitney U / (n m) over the last axis: x (..., n), y (..., m) -> (...)."""
    gt = (x[..., :, None] > y[..., None, :]).mean(axis=(-2, -1))
    eq = (x[..., :, None] == y[..., None, :]).mean(axis=(-2, -1))
    return gt + 0.5 * eq


def _interval(samples: list[np.ndarray], statistic, *, n_boot: int, confidence: float,
              seed: int | np.random.Generator | None) -> tuple[Any, Any]:
    from scipy.stats import bootstrap

    if not isinstance(n_boot, int | np.integer) or n_boot < 1:
        raise UserError(f"n_boot must be a positive int, got {n_boot!r}")
    if not 0.0 < confidence < 1.0:
        raise UserError(f"confidence must lie strictly between 0 and 1 (e.g. 0.95), got {confidence!r}")
    if any(s.size < 2 for s in samples):  # scipy needs two runs per stratum: the point estimate is all we have
        value = statistic(*samples, axis=-1)
        return value, value
    res = bootstrap(tuple(samples), statistic, n_resamples=int(n_boot), vectorized=True, axis=-1,
                    confidence_level=confidence, method="percentile", rng=np.random.default_rng(seed))
    return res.confidence_interval.low, res.confidence_interval.high


def probability_of_improvement(
    x: Any, y: Any, *, n_boot: int = 2000, confidence: float = 0.95, seed: int | np.random.Generator | None = 0
) -> dict[str, float]:
    """``P(X > Y)``: the chance that a run of X on a random task beats a run of Y on the same task.

    ``x``, ``y``: per-task scores of the two agents (same number of tasks, any number of runs each). Returns
    ``{"poi", "ci_low", "ci_high", "tasks"}``; 0.5 means no difference, 1 means every run of X beats every
    run of Y. Ties count one half.
    """
    tx, ty = _tasks(x, "x"), _tasks(y, "y")
    if len(tx) != len(ty):
        raise UserError(f"x has {len(tx)} task(s) and y {len(ty)}: compare the two entries on the same budgets")
    k = len(tx)

    def statistic(*samples: np.ndarray, axis: int = -1) -> np.ndarray:
        return np.mean([_poi_pair(samples[i], samples[k + i]) for i in range(k)], axis=0)

    point = float(statistic(*tx, *ty))
    low, high = _interval([*tx, *ty], statistic, n_boot=n_boot, confidence=confidence, seed=seed)
    return {"poi": point, "ci_low": float(low), "ci_high": float(high), "tasks": k}


def performance_profile(
    scores: Any, taus: Sequence[float] | np.ndarray, *, n_boot: int = 2000, confidence: float = 0.95,
    seed: int | np.random.Generator | None = 0,
) -> dict[str, np.ndarray]:
    """Score distribution ``F(tau)``: the fraction of runs with score ``> tau``, averaged over tasks.

    ``scores``: per-task runs of one agent; ``taus``: thresholds ``(t,)``. Returns ``{"tau", "profile",
    "ci_low", "ci_high"}``, arrays ``(t,)``; ``profile`` is non-increasing in ``tau``.
    """
    tasks = _tasks(scores, "scores")
    tau = as_float_array(taus, "taus").ravel()

    def statistic(*samples: np.ndarray, axis: int = -1) -> np.ndarray:
        # each sample (..., n) -> fraction above every tau (..., t); mean over tasks; tau moved to the front
        fr = np.mean([(s[..., None, :] > tau[:, None]).mean(axis=-1) for s in samples], axis=0)
        return np.moveaxis(fr, -1, 0)

    profile = np.asarray(statistic(*tasks), dtype=float)
    low, high = _interval(tasks, statistic, n_boot=n_boot, confidence=confidence, seed=seed)
    return {"tau": tau, "profile": profile, "ci_low": np.asarray(low, dtype=float),
            "ci_high": np.asarray(high, dtype=float)}
