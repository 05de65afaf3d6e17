"""Gradient descent on a victim's surrogate w.r.t. the action: autograd or zeroth-order estimators, a numpy loop
for closed-form gradients, and a one-row descent in Python floats for Gaussian policies (one episode's step, bit
for bit the array loop)."""

from __future__ import annotations

import math
from collections.abc import Callable
from operator import sub as _sub

import numpy as np
import torch

from robust_rl.errors import UserError

GRAD_MODES = ("autograd", "fd", "spsa")


def set_gradient_options(attack, *, steps: int, step_size: float, tol: float, random_start: bool,
                         init_radius: float | None, grad_mode: str, fd_eps: float) -> None:
    """Validate the options MAS and LAS share and set them on ``attack`` (ValueError names the bad one)."""
    from robust_rl.attacks.base import check_budget, check_positive_int

    attack.steps = check_positive_int(steps, "steps")
    attack.step_size = check_budget(step_size, "step_size")
    attack.tol = check_budget(tol, "tol")
    attack.random_start = bool(random_start)
    attack.init_radius = None if init_radius is None else check_budget(init_radius, "init_radius")
    if grad_mode not in GRAD_MODES:
        raise UserError(f"unknown grad_mode {grad_mode!r}; use one of {', '.join(GRAD_MODES)}")
    attack.grad_mode = grad_mode
    attack.fd_eps = check_budget(fd_eps, "fd_eps")


def surrogate_grad(f: Callable[[torch.Tensor], torch.Tensor], a: torch.Tensor, *, mode: str = "autograd",
                   fd_eps: float = 1e-3, rng: np.random.Generator | None = None) -> torch.Tensor:
    """∇_a f(a) for each row of ``a`` (m, d).

    ``"autograd"``: exact. ``"fd"``: coordinate-wise central differences, 2d fresh evaluations of f at the
    current iterate. ``"spsa"``: simultaneous perturbation, 2 evaluations with a random ±1 direction.
    (The released DDQN code reused two stale Q values across iterations; these estimators re-evaluate.)
    """
    if mode == "autograd":
        x = a.detach().requires_grad_(True)
        with torch.enable_grad():
            (g,) = torch.autograd.grad(f(x).sum(), x)
        return g
    with torch.no_grad():
        if mode == "fd":
            g = torch.empty_like(a)
            for i in range(a.shape[-1]):
                e = torch.zeros_like(a)
                e[:, i] = fd_eps
                g[:, i] = (f(a + e) - f(a - e)) / (2 * fd_eps)
            return g
        if mode == "spsa":
            rng = rng if rng is not None else np.random.default_rng()
            delta = torch.as_tensor(rng.integers(0, 2, tuple(a.shape)) * 2.0 - 1.0, dtype=a.dtype)
            diff = (f(a + fd_eps * delta) - f(a - fd_eps * delta)) / (2 * fd_eps)
            return diff.unsqueeze(-1) * delta
    raise UserError(f"unknown gradient mode {mode!r}; use one of {', '.join(GRAD_MODES)}")


def descend(
    f: Callable[[torch.Tensor], torch.Tensor] | None,
    start: np.ndarray,
    *,
    steps: int,
    step_size: float,
    mode: str = "autograd",
    project: Callable[[np.ndarray], np.ndarray] | None = None,
    tol: float = 0.0,
    fd_eps: float = 1e-3,
    rng: np.random.Generator | None = None,
    grad_np: Callable[[np.ndarray], np.ndarray] | None = None,
) -> tuple[np.ndarray, int]:
    """Up to ``steps`` iterations of â ← â − η ∇f(â) from ``start`` (m, d), float64 numpy in and out.

    ``project`` (optional, numpy) maps each iterate back into the feasible set (standard PGD). A row stops once its
    update is smaller than ``tol`` in ℓ∞ (a working early stop; ``tol = 0`` always runs ``steps``).
    Returns the final iterate and the number of iterations run. With ``mode="autograd"`` and a closed-form
    ``grad_np`` (numpy, (m, d) -> (m, d)) the loop runs in numpy: same iterates, a fraction of the overhead.
    """
    if grad_np is not None and mode == "autograd":
        return _descend_np(grad_np, start, steps=steps, step_size=step_size, project=project, tol=tol)
    a = torch.as_tensor(np.asarray(start, dtype=np.float64)).clone()
    active = torch.ones(a.shape[0], dtype=torch.bool)
    it = 0
    for it in range(1, steps + 1):  # noqa: B007 (returned: iterations run)
        g = surrogate_grad(f, a, mode=mode, fd_eps=fd_eps, rng=rng)
        new = a - step_size * g
        if project is not None:
            new = torch.from_numpy(project(new.numpy()))
        if not bool(torch.isfinite(new).all()):
            raise UserError(f"attack iterate became non-finite at gradient step {it} (step_size={step_size}); "
                             "lower step_size or use surrogate='density' / project_each_step=True")
        moved = (new - a).abs().amax(-1) if a.shape[-1] else torch.zeros(a.shape[0])
        a = torch.where(active.unsqueeze(-1), new, a)
        if tol > 0:
            active &= moved >= tol
            if not bool(active.any()):
                break
    return a.numpy(), it


def _descend_np(grad, start, *, steps, step_size, project, tol):
    # The per-step hot path of MAS (and LAS's batched descent): the same iterates as the plain loop
    #   new = a − η ∇f(a); a[active] = new[active]; active &= ‖new − a‖∞ ≥ tol; stop when none is active,
    # with fewer numpy calls on tiny arrays: while every row is active (``every``) the iterate is replaced
    # whole and one reduction decides whether any row stopped; ``start`` is never written to (the first
    # iteration always replaces the iterate), so it is not copied.
    a = np.asarray(start, dtype=np.float64)
    stopping = tol > 0
    every, active = True, None
    single = a.ndim == 2 and a.shape[0] == 1 and a.shape[1] > 0
    if single and project is None and steps >= 1:  # one row, unprojected: in Python floats where grad can
        row_terms = getattr(grad, "row_terms", None)
        terms = row_terms() if row_terms is not None else None
        if terms is not None:
            x, it = gaussian_descend_row(terms, a.tolist()[0], steps=steps, step_size=step_size, tol=tol)
            return np.array([x]), it
    it = 0
    for it in range(1, steps + 1):  # noqa: B007 (returned: iterations run)
        new = a - step_size * grad(a)
        if project is not None:
            new = project(new)
        if not stopping:
            a = new
            continue
        if single:  # one row: its ℓ∞ move in Python floats (a NaN iterate still ends in the check below)
            a, moved = new, max(map(abs, (new - a)[0].tolist()))
            if moved >= tol:
                continue
            break
        moved = _max_reduce(np.abs(new - a), axis=-1) if a.shape[-1] else np.zeros(a.shape[0])
        if every:
            a = new
            if a.shape[0] and _min_reduce(moved) >= tol:  # every row moved at least tol: all stay active
                continue
            every, active = False, moved >= tol
        else:
            a[active] = new[active]
            active &= moved >= tol
        if not active.any():
            break
    if it == 0:  # steps < 1: the start itself, as a copy
        a = np.array(a)
    if not _isfinite_all(a):
        raise UserError(f"attack iterate became non-finite (step_size={step_size}); lower step_size or use "
                         "surrogate='density' / project_each_step=True")
    return a, it


def gaussian_descend_row(terms: tuple, x: list, *, steps: int, step_size: float, tol: float,
                         ball: tuple | None = None) -> tuple[list, int]:
    """``descend`` for one row (one episode's step, unprojected iterates) on a diagonal Gaussian policy's density
    or log-density, in Python floats. ``terms`` = (μ, 1/σ², const, density) as the victim's gradient gives them
    (``GaussianGrad.row_terms``): ∇ log p = −(a − μ)/σ², ∇ p = p ∇ log p, p = exp(const − ½ Σ (a − μ)²/σ²).
    Returns (final iterate, iterations run), from ``x``; with ``ball`` = (z, r, u) it starts instead from
    x + r · (z / ‖z‖₂ · u) (``uniform_ball``'s ℓ2 point for the normal draws z and the radius factor u, scaled by
    r: MAS's random start) and returns (final iterate − x, iterations run).

    Bit for bit the array code (``uniform_ball``, ``GaussianGrad.__call__`` inside ``_descend_np``, â − a): per
    coordinate the same IEEE operations in the same order (numpy's sum over d < 8 values is sequential, and so
    is the loop here; p is numpy's exp of a Python float, the same loop as for an array), the same ℓ∞ move and
    stop test. Plain Python: per iteration one or two passes over the d coordinates and one numpy exp.
    Raises ValueError, as the array loop does, if the final iterate is not finite."""
    mu, inv_var, const, density = terms
    d = len(mu)
    if ball is None:
        start = list(x)
    else:
        z, r, u = ball
        if len(z) != d:
            raise ValueError(f"ball direction has {len(z)} coordinates for a {d}-dimensional action")
        total = 0.0  # uniform_sphere's norm: a sequential sum of squares (numpy's order for d < 8), sqrt, floor
        for zi in z:
            total = total + zi * zi
        norm = max(math.sqrt(total), 1e-300)
        start = [ai + r * (zi / norm * u) for ai, zi in zip(x, z)]  # a + r · (z / ‖z‖ · u), as MAS adds it
    out, it = _row_descent(mu, inv_var, const, start, steps, float(step_size), tol > 0, tol, bool(density))
    if not all(map(math.isfinite, out)):
        raise UserError(f"attack iterate became non-finite (step_size={step_size}); lower step_size or use "
                         "surrogate='density' / project_each_step=True")
    if ball is not None:
        out = list(map(_sub, out, x))
    return out, it


def _row_descent(mu: list, inv_var: list, const: float, xs: list, steps: int, eta: float, stopping: bool,
                 tol: float, density: bool) -> tuple[list, int]:
    """Up to ``steps`` iterations of x ← x − η g(x) on one row of Python floats; returns (x, iterations run).

    g is ``GaussianGrad``'s: with dᵢ = xᵢ − μᵢ, gᵢ = (−dᵢ · vᵢ) for the log-density and (−dᵢ · vᵢ) · p for the
    density, p = exp(c − 0.5 · (((0 + d₀d₀v₀) + d₁d₁v₁) + …)) summed left to right. With ``stopping`` the loop
    ends after the first iteration whose ℓ∞ move max|nᵢ − xᵢ| is not ≥ ``tol`` (a NaN move stops it too; the
    caller's finiteness check then raises), as ``_descend_np``'s one-row branch does."""
    it = 0
    coords = list(zip(mu, inv_var))
    for it in range(1, steps + 1):  # noqa: B007 (returned: iterations run)
        if density:
            total = 0.0
            for xi, (mi, vi) in zip(xs, coords):
                di = xi - mi
                total = total + di * di * vi
            p = _exp(const - 0.5 * total).item()
            new = [xi - eta * (-(xi - mi) * vi * p) for xi, (mi, vi) in zip(xs, coords)]
        else:
            new = [xi - eta * (-(xi - mi) * vi) for xi, (mi, vi) in zip(xs, coords)]
        if stopping:
            moved = max(map(abs, map(_sub, new, xs)))
            xs = new
            if not moved >= tol:
                break
        else:
            xs = new
    return xs, it


_exp = np.exp
_max_reduce, _min_reduce = np.maximum.reduce, np.minimum.reduce  # ndarray.max/min minus their Python wrappers


def _isfinite_all(x: np.ndarray) -> bool:
    return bool(np.logical_and.reduce(np.isfinite(x), axis=None))
