"""Gradient descent on a victim's surrogate w.r.t. the action: autograd or zeroth-order estimators."""

from __future__ import annotations

import math
from collections.abc import Callable
from operator import sub as _sub

import numpy as np
import torch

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
        raise ValueError(f"unknown grad_mode {grad_mode!r}; use one of {', '.join(GRAD_MODES)}")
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
    raise ValueError(f"unknown gradient mode {mode!r}; use one of {', '.join(GRAD_MODES)}")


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
            raise ValueError(f"attack iterate became non-finite at gradient step {it} (step_size={step_size}); "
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
        row_step = getattr(grad, "row_step", None)
        step = row_step(step_size) if row_step is not None else None
        if step is not None:
            x, it = descend_row(step, a[0].tolist(), steps=steps, tol=tol, step_size=step_size)
            return np.array([x], dtype=np.float64), it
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
        raise ValueError(f"attack iterate became non-finite (step_size={step_size}); lower step_size or use "
                         "surrogate='density' / project_each_step=True")
    return a, it


def descend_row(step: Callable[[list], list], x: list, *, steps: int, tol: float,
                step_size: float | None = None) -> tuple[list, int]:
    """``descend``'s loop for one row (one episode's step, unprojected iterates) in Python floats: ``step`` maps
    the iterate (a list) to â − η ∇f(â) (``grad.row_step(η)``, with the IEEE operations of the array loop), and
    the ℓ∞ move and the stop test are the array loop's, so the iterates are the same, at a fraction of numpy's
    per-call cost. Returns (final iterate, iterations run); raises ValueError, as the array loop does, if the
    final iterate is not finite (``step_size`` only names the step in that message)."""
    stopping = tol > 0
    it = 0
    for it in range(1, steps + 1):  # noqa: B007 (returned: iterations run)
        new = step(x)
        if stopping:
            moved = max(map(abs, map(_sub, new, x)))
            x = new
            if not moved >= tol:  # (a NaN move stops too, and ends in the check below)
                break
        else:
            x = new
    if not all(map(math.isfinite, x)):
        raise ValueError(f"attack iterate became non-finite (step_size={step_size}); lower step_size or use "
                         "surrogate='density' / project_each_step=True")
    return x, it


_max_reduce, _min_reduce = np.maximum.reduce, np.minimum.reduce  # ndarray.max/min minus their Python wrappers


def _isfinite_all(x: np.ndarray) -> bool:
    return bool(np.logical_and.reduce(np.isfinite(x), axis=None))
