"""Exact Euclidean projections onto ℓp balls and the LAS mixed-norm ball. Pure functions, batched.

Shapes: ``x`` is ``(..., n)``; norms are taken over the last dimension and everything before it is a batch.
A radius is a float or a tensor broadcastable to ``x.shape[:-1]``. Points already inside the ball are
returned unchanged (bit for bit); radius 0 gives zeros; NaN or inf inputs raise ``ValueError``.

- p = 2: rescale to the sphere when outside.  p = inf: clamp.
- p = 1: soft-thresholding with the threshold found by sorting (Duchi et al. 2008), O(n log n), exact.
- Mixed ball over ``X = [δ_1 … δ_H]`` of shape ``(..., H, d)`` (docs/attacks.md, the LAS "double projection"):
  n_k = ‖δ_k‖_{p_s}; v = P_{ℓ_{p_t}(B)}(n); δ'_k = P_{ℓ_{p_s}(v_k)}(δ_k). For p_s = 2 this is the exact
  projection onto {X : ‖(‖δ_k‖₂)_k‖_{p_t} ≤ B} (Frobenius ball for p_t = 2, group-lasso ball for p_t = 1);
  for p_s = 1 it is the paper's heuristic: always feasible, not in general the nearest point.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from robust_rl.errors import UserError

_NAMES = {"l1": 1.0, "1": 1.0, "l2": 2.0, "2": 2.0, "linf": math.inf, "inf": math.inf}
_ORDERS = (1.0, 2.0, math.inf)
# ufunc reductions called directly: ndarray.sum/min/max/all/any minus their Python-level wrappers (the same
# reductions, so the same results), for the per-step projection on tiny arrays
_sum, _min, _max = np.add.reduce, np.minimum.reduce, np.maximum.reduce
_all, _any, _isfinite = np.logical_and.reduce, np.logical_or.reduce, np.isfinite


def norm_order(p: float | int | str) -> float:
    """Parse a norm order: 1, 2, inf or 'l1', 'l2', 'linf'. Anything else raises ValueError."""
    if type(p) is float and p in _ORDERS:  # already parsed (the attacks' hot paths pass their own spatial_p)
        return p
    if isinstance(p, str):
        key = p.strip().lower()
        if key in _NAMES:
            return _NAMES[key]
    elif not isinstance(p, bool) and isinstance(p, (int, float)) and float(p) in (1.0, 2.0, math.inf):
        return float(p)
    raise UserError(f"unsupported norm {p!r}; use 1, 2 or inf (or 'l1', 'l2', 'linf')")


def norm_name(p: float | int | str) -> str:
    return {1.0: "l1", 2.0: "l2", math.inf: "linf"}[norm_order(p)]


def lp_norm(x: torch.Tensor, p: float | int | str) -> torch.Tensor:
    """ℓp norm over the last dimension."""
    return torch.linalg.vector_norm(x, ord=norm_order(p), dim=-1)


def _check_finite(x: torch.Tensor, what: str) -> None:
    if not bool(torch.isfinite(x).all()):
        bad = "NaN" if bool(torch.isnan(x).any()) else "inf"
        raise ValueError(f"{what} contains {bad}; check the victim's outputs and the attack's step size")


def _radius(radius: float | torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    r = torch.as_tensor(radius, dtype=x.dtype, device=x.device)
    _check_finite(r, "radius")
    if bool((r < 0).any()):
        raise UserError(f"radius must be >= 0, got {r.min().item()}; budgets are non-negative")
    return torch.broadcast_to(r, x.shape[:-1])


def project_lp_ball(x: torch.Tensor, radius: float | torch.Tensor, p: float | int | str) -> torch.Tensor:
    """Euclidean projection of each row of ``x`` (last dim) onto {y : ‖y‖_p ≤ radius}."""
    if not torch.is_tensor(x):
        raise TypeError(f"x must be a torch.Tensor, got {type(x).__name__}")
    order = norm_order(p)
    _check_finite(x, "input to project_lp_ball")
    r = _radius(radius, x)
    if x.shape[-1] == 0:
        return x.clone()
    if order == math.inf:
        return torch.where(x.abs() <= r.unsqueeze(-1), x, torch.clamp(x, -r.unsqueeze(-1), r.unsqueeze(-1)))
    norm = torch.linalg.vector_norm(x, ord=order, dim=-1)
    inside = (norm <= r).unsqueeze(-1)
    if order == 2.0:
        scale = torch.where(norm > 0, r / torch.where(norm > 0, norm, torch.ones_like(norm)), torch.zeros_like(norm))
        return torch.where(inside, x, x * scale.unsqueeze(-1))
    # p = 1 (Duchi et al. 2008): θ = (Σ_{j≤ρ} u_j − r) / ρ with u sorted descending and
    # ρ = max{j : u_j − (Σ_{i≤j} u_i − r)/j > 0}; result = sign(x)·max(|x| − θ, 0).
    u = torch.sort(x.abs(), dim=-1, descending=True).values
    css = torch.cumsum(u, dim=-1)
    j = torch.arange(1, x.shape[-1] + 1, dtype=x.dtype, device=x.device)
    cond = u - (css - r.unsqueeze(-1)) / j > 0
    last_true = (cond * torch.arange(1, x.shape[-1] + 1, device=x.device)).argmax(-1, keepdim=True)
    theta = (css.gather(-1, last_true) - r.unsqueeze(-1)) / (last_true + 1).to(x.dtype)
    projected = torch.sign(x) * torch.clamp(x.abs() - theta, min=0)
    zero = (r == 0).unsqueeze(-1)
    projected = torch.where(zero, torch.zeros_like(x), projected)
    return torch.where(inside, x, projected)


def project_lp_ball_np(x: np.ndarray, radius: float | np.ndarray, p: float | int | str) -> np.ndarray:
    """NumPy twin of ``project_lp_ball`` (same algorithm; equal up to the rounding of the ℓ2 norm; tested),
    for the per-step hot path where a handful of torch calls on tiny arrays would dominate the cost."""
    order = norm_order(p)
    x = np.asarray(x, dtype=np.float64)
    if order == 2.0 and x.ndim:  # the squared norms first: finite iff x is (unless they overflow: then look)
        sq = _sum(x * x, axis=-1)
        if sq.size == 1 and x.shape[-1]:
            return _project_l2_row(x, sq.item(), radius)
        finite = math.isfinite(_sum(sq, axis=None)) or _all(_isfinite(x), axis=None)
    else:
        finite = _all(_isfinite(x), axis=None)
    if not finite:
        raise ValueError(f"input to project_lp_ball contains {'NaN' if np.isnan(x).any() else 'inf'}; "
                         "check the victim's outputs and the attack's step size")
    if isinstance(radius, float | int) and not isinstance(radius, bool):  # the common scalar case: no arrays
        if not (math.isfinite(radius) and radius >= 0):
            raise UserError(f"radius must be finite and >= 0, got {radius}; budgets are non-negative")
        r = float(radius)
    else:
        r = radius if type(radius) is np.ndarray and radius.dtype == np.float64 and radius.shape == x.shape[:-1] \
            else np.broadcast_to(np.asarray(radius, dtype=np.float64), x.shape[:-1])  # (a cap per row: as given)
        # finite and >= 0 everywhere, in two reductions (NaN fails the first: min propagates it)
        if r.size and not (_min(r, axis=None) >= 0.0 and _max(r, axis=None) < math.inf):
            raise UserError(f"radius must be finite and >= 0, got {np.min(r)}; budgets are non-negative")
    if x.shape[-1] == 0:
        return x.copy()
    r_col = r if isinstance(r, float) else r[..., None]
    if order == math.inf:
        return np.clip(x, -r_col, r_col)
    if order == 2.0:
        norm = np.sqrt(sq)[..., None]
        # Inside: factor exactly 1.0, so x comes back bit for bit; outside: rescale onto the sphere (there
        # norm > r >= 0, so r / norm is the factor the general expression below selects).
        outside = norm > r_col
        k = np.count_nonzero(outside)
        if k == 0:
            return x.copy()  # x * 1.0, bit for bit
        if k == outside.size:
            return x * (r_col / norm)
        return x * np.where(outside, r_col / np.where(norm > 0.0, norm, 1.0), 1.0)
    if isinstance(r, float):
        r = np.full(x.shape[:-1], r)
    norm = np.abs(x).sum(-1)
    outside = norm > r
    out = x.copy()
    if outside.any():
        xo, ro = x[outside], r[outside]
        u = -np.sort(-np.abs(xo), axis=-1)
        css = np.cumsum(u, axis=-1)
        j = np.arange(1, x.shape[-1] + 1)
        cond = u - (css - ro[:, None]) / j > 0
        last = np.argmax(cond * j, axis=-1)
        theta = (css[np.arange(len(xo)), last] - ro) / (last + 1)
        proj = np.sign(xo) * np.maximum(np.abs(xo) - theta[:, None], 0.0)
        proj[ro == 0] = 0.0
        out[outside] = proj
    return out


def _project_l2_row(x: np.ndarray, sq: float, radius) -> np.ndarray:
    """``project_lp_ball_np`` for one row in ℓ2 (MAS, random and a single episode's learned step), in Python
    scalars: the same checks in the same order, the same IEEE operations (sqrt, division and the product with
    x are correctly rounded in numpy and Python alike), so the same result bit for bit."""
    if not (math.isfinite(sq) or _all(_isfinite(x), axis=None)):
        raise ValueError(f"input to project_lp_ball contains {'NaN' if np.isnan(x).any() else 'inf'}; "
                         "check the victim's outputs and the attack's step size")
    if isinstance(radius, float | int) and not isinstance(radius, bool):
        if not (math.isfinite(radius) and radius >= 0):
            raise UserError(f"radius must be finite and >= 0, got {radius}; budgets are non-negative")
        r = float(radius)
    else:
        r_arr = np.asarray(radius, dtype=np.float64)
        if r_arr.shape != x.shape[:-1]:  # a radius that does not broadcast to the row: the general path's error
            np.broadcast_to(r_arr, x.shape[:-1])
        r = r_arr.item()
        if not (r >= 0.0 and r < math.inf):
            raise UserError(f"radius must be finite and >= 0, got {r}; budgets are non-negative")
    norm = math.sqrt(sq)
    if not norm > r:
        return x.copy()  # inside: x * 1.0, bit for bit
    return x * (r / norm)  # outside (norm > r >= 0)


def mixed_norm(X: torch.Tensor, spatial_p: float | int | str, temporal_p: float | int | str) -> torch.Tensor:
    """‖(‖δ_k‖_{p_s})_k‖_{p_t} for ``X`` of shape (..., H, d) -> (...)."""
    return lp_norm(lp_norm(X, spatial_p), temporal_p)


def project_mixed_ball(
    X: torch.Tensor,
    radius: float | torch.Tensor,
    spatial_p: float | int | str,
    temporal_p: float | int | str,
) -> torch.Tensor:
    """Two-step projection of ``X`` (..., H, d) onto the mixed ball of radius ``radius`` (shape (...)).

    1. n_k = ‖δ_k‖_{p_s};  2. v = P_{ℓ_{p_t} ball(radius)}(n);  3. δ'_k = P_{ℓ_{p_s} ball(v_k)}(δ_k).
    """
    if not torch.is_tensor(X) or X.dim() < 2:
        raise ValueError(f"X must be a tensor of shape (..., H, action_dim), got {getattr(X, 'shape', X)}")
    _check_finite(X, "input to project_mixed_ball")
    n = lp_norm(X, spatial_p)
    v = project_lp_ball(n, radius, temporal_p)
    return project_lp_ball(X, v, spatial_p)


def project_mixed_ball_np(X: np.ndarray, radius, spatial_p, temporal_p) -> np.ndarray:
    """NumPy twin of ``project_mixed_ball`` (same results; tested)."""
    X = np.asarray(X, dtype=np.float64)
    if X.ndim < 2:
        raise ValueError(f"X must have shape (..., H, action_dim), got {X.shape}")
    ps, pt = norm_order(spatial_p), norm_order(temporal_p)
    n = np.linalg.norm(X, ord=ps, axis=-1) if ps != 2.0 else np.sqrt((X * X).sum(-1))
    v = project_lp_ball_np(n, radius, pt)
    return project_lp_ball_np(X, v, ps)


def dual_order(p: float | int | str) -> float:
    """The dual norm's order q, 1/p + 1/q = 1 (used by optimality certificates in the tests)."""
    order = norm_order(p)
    return {1.0: math.inf, 2.0: 2.0, math.inf: 1.0}[order]
