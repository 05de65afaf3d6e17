"""The planning attack's candidate δ sequences: their window layout, projection, pattern continuation, random draws.

Shapes: m rows (the episodes planning now), C candidates, L rollout steps, d action dims. Row i is ``hs[i]`` steps
from the end of its current window; rollout step k < hs[i] lies in that window (block 0), later steps in the
following windows of ``horizon`` steps (blocks 1, 2, …).
"""

from __future__ import annotations

import numpy as np

from robust_rl.attacks.projections import project_mixed_ball_np
from robust_rl.attacks.sampling import uniform_sphere
from robust_rl.errors import UserError


def layout(hs: np.ndarray, tail: int, horizon: int) -> tuple[int, np.ndarray, np.ndarray]:
    """(L, block, pos): L = max(hs) + tail, and per row and rollout step k the window block (0 = the current
    window) and the position in it, both (m, L)."""
    L = int(hs.max()) + tail
    k, h = np.arange(L)[None, :], hs[:, None]
    block = np.where(k < h, 0, 1 + (k - h) // horizon)
    pos = np.where(k < h, k, (k - h) % horizon)
    return L, block, pos


def project_candidates(X: np.ndarray, hs: np.ndarray, remaining: np.ndarray, *, budget: float, tail: int,
                       horizon: int, spatial_p: float, temporal_p: float) -> np.ndarray:
    """Candidates X (m, C, L, d) projected onto their feasible set: the current window's steps into the mixed-norm
    ball of radius ``remaining`` (m,), every later window's into the ball of radius ``budget``."""
    m, C, L, d = X.shape
    _L, block, pos = layout(hs, tail, horizon)
    block, pos = block[:, :L], pos[:, :L]
    nb = int(block.max()) + 1
    Y = np.zeros((m, C, nb, horizon, d))
    ii = np.arange(m)[:, None]
    Y[ii, :, block, pos] = X.transpose(0, 2, 1, 3)
    radius = np.full((m, 1, nb), budget)
    radius[:, 0, 0] = remaining
    Y = project_mixed_ball_np(Y, radius, spatial_p, temporal_p)
    return Y[ii, :, block, pos].transpose(0, 2, 1, 3)


def continue_window(first: np.ndarray, hist: np.ndarray, hs: np.ndarray, L: int, *, tail: int,
                    horizon: int) -> np.ndarray:
    """(m, C, hmax, d) plans for the current window (row i: its first hs[i] steps) -> (m, C, L, d): the window's
    pattern (``hist`` (m, horizon, d), the δ's executed in it so far, then the plan) repeated in every later
    window."""
    m, C, hmax, d = first.shape
    window = np.broadcast_to(hist[:, None], (m, C, horizon, d)).copy()
    ri, ki = np.nonzero(np.arange(hmax)[None, :] < hs[:, None])
    window[ri, :, horizon - hs[ri] + ki] = first[ri, :, ki]
    _L, _block, pos = layout(hs, tail, horizon)
    ii = np.arange(m)[:, None]
    after = window[ii, :, pos[:, :L]].transpose(0, 2, 1, 3)
    k = np.arange(L)[None, :]
    head = first[ii, :, np.minimum(k, hmax - 1)].transpose(0, 2, 1, 3)
    return np.where((k < hs[:, None])[:, None, :, None], head, after)


def random_candidates(rng: np.random.Generator, n: int, *, hs: np.ndarray, remaining: np.ndarray, hist: np.ndarray,
                      center: np.ndarray, L: int, per_step: float, noise: float, tail: int, horizon: int,
                      spatial_p: float) -> np.ndarray:
    """(m, n, L, d) random candidates, drawn from ``rng`` in this order: n − 2⌊n/3⌋ uniform in the current window's
    ball of radius ``remaining`` (the pattern continued into the tail), ⌊n/3⌋ constant directions at the per-step
    budget ``per_step`` that fits every window, and ⌊n/3⌋ around ``center`` (m, L, d) with spread
    ``noise`` · ``per_step``."""
    m, d = len(hs), hist.shape[-1]
    n_uni = n - 2 * (n // 3)
    n_const = n // 3
    n_noise = n // 3
    hmax = int(hs.max())
    g = rng.standard_normal((m, n_uni, hmax, d))
    norms = np.sqrt((g * g).sum((-1, -2), keepdims=True))
    radius = remaining[:, None, None, None] * rng.random((m, n_uni, 1, 1)) ** (1.0 / (hmax * d))
    uni = continue_window(g / np.maximum(norms, 1e-300) * radius, hist, hs, L, tail=tail, horizon=horizon)
    dirs = uniform_sphere(m * n_const, d, spatial_p, rng).reshape(m, n_const, 1, d) * per_step
    const = np.broadcast_to(dirs, (m, n_const, L, d))
    noisy = center[:, None] + noise * per_step * rng.standard_normal((m, n_noise, L, d))
    return np.concatenate([uni, const, noisy], axis=1)


def as_pattern(universal) -> np.ndarray | None:
    """The universal pattern as a finite (P, d) float64 array (from an array or an object with ``.pattern``)."""
    if universal is None:
        return None
    pattern = getattr(universal, "pattern", universal)
    pattern = np.asarray(pattern, dtype=np.float64)
    if pattern.ndim == 1:
        pattern = pattern[None]
    if pattern.ndim != 2 or pattern.shape[0] < 1 or not np.isfinite(pattern).all():
        raise UserError(f"universal must be a finite (P, action_dim) array of δ's, got shape {pattern.shape}")
    return pattern
