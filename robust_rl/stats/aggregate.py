"""Aggregate statistics of a sample (rliable-style: pure functions, seeded bootstrap).

``iqm``, ``iqr``, ``bootstrap_ci`` and ``summarize`` take array-likes of floats and reduce the last axis unless
told otherwise. Bootstrap intervals are percentile intervals over i.i.d. resamples, computed by
``scipy.stats.bootstrap`` (method "percentile") from ``np.random.default_rng(seed)``.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from typing import Any

import numpy as np

from robust_rl.errors import UserError

__all__ = ["as_float_array", "bootstrap_ci", "iqm", "iqr", "summarize"]

# Resampled values held in memory at once by bootstrap_ci (float64: 128 MiB); larger jobs run in chunks.
_BOOT_CHUNK_ELEMENTS = 1 << 24


# ----------------------------------------------------------------------------------------- array statistics


def as_float_array(x: Any, name: str = "x") -> np.ndarray:
    """``x`` as a float array (at least 1-D); ValueError if it is empty, non-numeric or not finite."""
    try:
        a = np.atleast_1d(np.asarray(x, dtype=float))
    except (TypeError, ValueError) as e:
        raise UserError(f"{name} must be numeric; could not convert it to float ({e})") from e
    if a.size == 0:
        raise UserError(f"{name} is empty (shape {a.shape}): need at least one value")
    finite = np.isfinite(a)
    if not finite.all():
        bad = np.flatnonzero(~finite.ravel())
        raise UserError(
            f"{name} contains {bad.size} NaN/inf value(s) (first at flat index {int(bad[0])}): "
            "drop or re-evaluate those episodes before computing statistics"
        )
    return a


def _scalar(v: np.ndarray | float) -> float | np.ndarray:
    return float(v) if np.ndim(v) == 0 else np.asarray(v)


def iqm(x: Any, axis: int | None = -1) -> float | np.ndarray:
    """Interquartile mean: the mean of the middle 50% of the values along ``axis``.

    Same definition as rliable / ``scipy.stats.trim_mean(x, 0.25)``: with ``n`` values, drop the
    ``floor(0.25 * n)`` smallest and as many largest, average the rest (so for ``n < 4`` it is the mean).
    ``x``: array ``(..., n)``; ``axis=None`` flattens first. Returns a float, or an array of ``x``'s shape
    without ``axis``.
    """
    a = as_float_array(x)
    if axis is None:
        a, axis = a.ravel(), -1
    n = a.shape[axis]
    cut = int(0.25 * n)
    middle = np.take(np.sort(a, axis=axis), np.arange(cut, n - cut), axis=axis)
    return _scalar(middle.mean(axis=axis))


def iqr(x: Any, axis: int | None = -1) -> float | np.ndarray:
    """Interquartile range ``q75 - q25`` along ``axis`` (linear-interpolated percentiles, as numpy/scipy)."""
    a = as_float_array(x)
    q25, q75 = np.percentile(a, [25.0, 75.0], axis=axis)
    return _scalar(q75 - q25)


def _accepts_axis(statistic: Callable[..., Any]) -> bool:
    try:
        params = inspect.signature(statistic).parameters
    except (TypeError, ValueError):  # some builtins / ufunc-likes: assume numpy-style
        return True
    return "axis" in params or any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())


def bootstrap_ci(
    x: Any, statistic: Callable[..., Any] = np.mean, *, n_boot: int = 2000, confidence: float = 0.95,
    seed: int | np.random.Generator | None = 0,
) -> tuple[float, float] | tuple[np.ndarray, np.ndarray]:
    """Percentile bootstrap confidence interval of ``statistic`` over the last axis of ``x``.

    ``x``: array ``(..., n)``; each of the ``n_boot`` resamples draws ``n`` indices with replacement
    (the same indices for every leading position, i.e. rows of a batch are resampled jointly).
    ``statistic``: called as ``statistic(resamples, axis=-1)`` on an array ``(..., n_boot, n)`` when it
    takes an ``axis`` argument (``np.mean``, ``np.median``, :func:`iqm`), otherwise applied per 1-D resample.
    Returns ``(low, high)``: the ``(1 - confidence) / 2`` and ``(1 + confidence) / 2`` percentiles of the
    bootstrap distribution, floats for 1-D ``x``, arrays ``x.shape[:-1]`` otherwise.

    ``n == 1`` gives the degenerate interval ``(statistic(x), statistic(x))``. Empty input, NaN/inf values,
    ``n_boot < 1`` or ``confidence`` outside (0, 1) raise ValueError. Deterministic for an int ``seed``.
    """
    a = as_float_array(x)
    if not isinstance(n_boot, int | np.integer) or n_boot < 1:
        raise UserError(f"n_boot must be a positive int, got {n_boot!r}")
    if not 0.0 < confidence < 1.0:
        raise UserError(f"confidence must lie strictly between 0 and 1 (e.g. 0.95), got {confidence!r}")
    n, batch = a.shape[-1], a.shape[:-1]
    if n == 1:  # scipy needs two observations; one value has the degenerate interval
        value = np.asarray(statistic(a, axis=-1) if _accepts_axis(statistic) else
                           np.apply_along_axis(statistic, -1, a), dtype=float)
        return _scalar(value.reshape(batch)), _scalar(value.reshape(batch))  # type: ignore[return-value]
    from scipy.stats import bootstrap

    chunk = max(1, _BOOT_CHUNK_ELEMENTS // max(1, int(np.prod(batch, dtype=np.int64)) * n))
    # scipy draws rng.integers(0, n, (n_boot, n)) and indexes the last axis with them: the same indices for
    # every leading position, the percentile interval of np.percentile (linear), as the hand-written version did.
    res = bootstrap((a,), statistic, n_resamples=int(n_boot), batch=chunk, vectorized=_accepts_axis(statistic),
                    axis=-1, confidence_level=confidence, method="percentile", rng=np.random.default_rng(seed))
    low, high = np.asarray(res.confidence_interval.low), np.asarray(res.confidence_interval.high)
    if low.shape != batch:
        raise ValueError(f"statistic must reduce the last axis to one number: expected shape {batch}, "
                         f"got {low.shape}")
    return _scalar(low), _scalar(high)  # type: ignore[return-value]


def summarize(
    x: Any, *, n_boot: int = 2000, confidence: float = 0.95, seed: int | np.random.Generator | None = 0
) -> dict[str, float]:
    """Summary of a 1-D sample ``x`` of shape ``(n,)`` (e.g. the returns of one cell).

    Keys: ``n`` (int), ``mean``, ``std`` (sample std, ``ddof=1``; NaN for ``n == 1``), ``median``,
    ``q25``, ``q75``, ``iqr`` (``q75 - q25``), ``iqm`` (:func:`iqm`), ``ci_low`` / ``ci_high``
    (:func:`bootstrap_ci` of the mean).
    """
    a = as_float_array(x)
    if a.ndim != 1:
        raise ValueError(f"summarize takes a 1-D sample, got shape {a.shape}: pass one cell's values")
    q25, median, q75 = np.percentile(a, [25.0, 50.0, 75.0])
    low, high = bootstrap_ci(a, np.mean, n_boot=n_boot, confidence=confidence, seed=seed)
    std = float(a.std(ddof=1)) if a.size > 1 else float("nan")
    return {"n": int(a.size), "mean": float(a.mean()), "std": std, "median": float(median), "q25": float(q25),
            "q75": float(q75), "iqr": float(q75 - q25), "iqm": float(iqm(a)), "ci_low": float(low),
            "ci_high": float(high)}
