"""The worst case of a NAF critic over an action perturbation ball, solved exactly.

NAF's critic is a concave quadratic in the action, ``Q(s, a) = V - 1/2 (a - mu)^T P (a - mu)`` with P
symmetric positive definite. An adversary that adds ``delta`` with ``||delta||_2 <= eps`` to the action ``a``
can lower Q at most to::

    min_{||delta|| <= eps} Q(s, a + delta) = V - 1/2 max_{||delta|| <= eps} (x + delta)^T P (x + delta),  x = a - mu

The inner problem maximises a convex quadratic over a ball, so its maximum is on the sphere
``||delta|| = eps``; it is a trust-region subproblem with an exact solution. With ``P = U diag(lam) U^T`` and
``y = U^T x``, stationarity gives ``delta = U z`` with ``z_i = lam_i y_i / (nu - lam_i)`` for a multiplier
``nu >= lam_max`` fixed by ``||z|| = eps`` (``phi(nu) = sum_i (lam_i y_i / (nu - lam_i))^2`` decreases on
``(lam_max, inf)``, so bisection finds it). In the "hard case" (``y`` has no component on the top
eigenvector(s) and ``phi(lam_max) < eps^2``) ``nu = lam_max`` and the remaining length goes along the top
eigenvector. Everything is batched over a leading dimension; it costs one ``eigh`` of a d x d matrix per row.

Used by :class:`robust_rl.algos.naf.NAF` (``robust_eps``, ``robust_weight``) to put the worst case into the
TD target, in the spirit of PR-MDP (Tessler et al. 2019) and WocaR (Liang et al. 2022): the next state's value
assumes the next action may be pushed anywhere in the ball. The box constraint on executed actions is ignored
here, which makes the bound pessimistic (the clipped worst case is never lower than this).
"""

from __future__ import annotations

import torch as th

from robust_rl.errors import UserError

_BISECTION_STEPS = 60


def worst_case_delta(x: th.Tensor, P: th.Tensor, eps: float | th.Tensor) -> th.Tensor:
    """The maximiser ``delta`` (n, d) of ``(x + delta)^T P (x + delta)`` over ``||delta||_2 <= eps``.

    :param x: Offsets ``a - mu`` (n, d)
    :param P: Symmetric positive semi-definite matrices (n, d, d)
    :param eps: Radius (a float >= 0, or a tensor broadcastable to (n,))
    """
    if not th.isfinite(x).all() or not th.isfinite(P).all():
        raise ValueError("worst_case_delta got non-finite inputs (NaN/inf in the action offset or in P)")
    out_dtype = x.dtype
    x, P = x.double(), P.double()  # float64 inside: the tiny clamps below underflow in float32
    n, _d = x.shape
    eps_t = th.as_tensor(eps, dtype=x.dtype, device=x.device).expand(n).clone()
    if (eps_t < 0).any():
        raise UserError(f"eps must be >= 0, got {eps}")
    lam, U = th.linalg.eigh(0.5 * (P + P.transpose(-1, -2)))  # ascending eigenvalues, U's columns
    lam = lam.clamp_min(0.0)
    y = (U.transpose(-1, -2) @ x.unsqueeze(-1)).squeeze(-1)
    lam_max = lam[:, -1]
    tol = 1e-9 * lam_max.clamp_min(1e-30)
    top = lam >= (lam_max - tol).unsqueeze(-1)  # the top eigenspace (it may be degenerate)
    num = lam * y  # z_i = num_i / (nu - lam_i)
    eps2 = eps_t * eps_t

    def z_of(nu, keep_top=True):
        gap = (nu.unsqueeze(-1) - lam).clamp_min(1e-150)
        z = th.where(num != 0, num / gap, th.zeros_like(num))
        return z if keep_top else th.where(top, th.zeros_like(z), z)

    # Hard case: y has (numerically) no weight on the top eigenspace, and the off-top solution at
    # nu = lam_max is still shorter than eps: then nu = lam_max and the rest goes along the top eigenvector.
    y_top_sq = th.where(top, y * y, th.zeros_like(y)).sum(-1)
    z_off = z_of(lam_max, keep_top=False)
    hard = (y_top_sq <= 1e-24 * (1.0 + (x * x).sum(-1))) & ((z_off * z_off).sum(-1) <= eps2)
    # Easy case: ||z(nu)|| decreases on (lam_max, inf); ||z(nu)|| <= ||P y|| / (nu - lam_max) brackets the root.
    lo = lam_max.clone()
    hi = lam_max + th.sqrt((num * num).sum(-1)) / eps_t.clamp_min(1e-150) + 1e-12 * (1.0 + lam_max)
    for _ in range(_BISECTION_STEPS):
        mid = 0.5 * (lo + hi)
        z = z_of(mid)
        too_long = (z * z).sum(-1) > eps2
        lo = th.where(too_long, mid, lo)
        hi = th.where(too_long, hi, mid)
    z = z_of(hi)
    if hard.any():
        rest = th.sqrt((eps2 - (z_off * z_off).sum(-1)).clamp_min(0.0))
        along_top = th.zeros_like(z)
        along_top[:, -1] = 1.0  # eigh's last eigenvector lies in the top eigenspace; either sign is optimal
        z = th.where(hard.unsqueeze(-1), z_off + rest.unsqueeze(-1) * along_top, z)
    delta = (U @ z.unsqueeze(-1)).squeeze(-1)
    # Put it exactly on the sphere (bisection leaves ~1e-15 relative error); when x = 0 or P = 0 every point of
    # the sphere is optimal and z is 0: take the top eigenvector.
    norm = delta.norm(dim=-1, keepdim=True)
    fallback = U[:, :, -1]
    delta = th.where(norm > 0, delta / norm.clamp_min(1e-300), fallback) * eps_t.unsqueeze(-1)
    if not th.isfinite(delta).all():  # pragma: no cover - a bug, never a silent wrong target
        raise ValueError("worst_case_delta produced a non-finite maximiser; please report the inputs")
    return delta.to(out_dtype)


def worst_case_q(value: th.Tensor, mu: th.Tensor, P: th.Tensor, actions: th.Tensor,
                 eps: float | th.Tensor) -> th.Tensor:
    """``min_{||delta||_2 <= eps} V - 1/2 (a + delta - mu)^T P (a + delta - mu)``, shape (n,), exact.

    Differentiable in ``value``, ``mu`` and ``P`` through the quadratic at the (detached) maximiser — the
    envelope theorem makes that the right gradient of the minimum.
    """
    x = actions - mu
    with th.no_grad():
        delta = worst_case_delta(x.detach(), P.detach(), eps)
    w = (x + delta).unsqueeze(-1)
    return value - 0.5 * (w.transpose(-1, -2) @ P @ w).squeeze(-1).squeeze(-1)
