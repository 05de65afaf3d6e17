"""MAS — Myopic Action Space attack (Lee et al. 2020, Alg. 2)."""

from __future__ import annotations

from operator import sub as _sub

import numpy as np

from robust_rl.attacks.base import Attack
from robust_rl.attacks.gradients import descend, gaussian_descend_row, set_gradient_options
from robust_rl.attacks.projections import project_lp_ball_np
from robust_rl.attacks.sampling import uniform_ball


class MAS(Attack):
    """At every step: K gradient-descent steps on the victim's surrogate w.r.t. the action, then project.

    â ← â − η ∇_a surrogate(s_t, â) from â_0 = a_t (+ a seeded random point in the ball, ``random_start``:
    a Gaussian policy's density and NAF's Q have zero gradient at the deterministic action); δ_t is the
    projection of â − a_t onto the ℓ_{p_s} ball of radius b. ``project_each_step=True`` projects every
    iterate (standard PGD) instead of once after K steps (paper). A row stops early once its update is below
    ``tol`` in env action units, ℓ∞ (default 1e-4; the released code's stop test never fired).
    Gradients: ``grad_mode`` "autograd" (default), "fd" or "spsa" (the paper's sampling-based DDQN mode,
    done correctly).

    Norm: ℓ_{p_s} per step. Budget: b per step, env action units (``relative=True``: fraction of the box's
    ℓ_{p_s} diameter). To compare with LAS at (B, H) use b = B / H (the paper's choice).
    Paper-code defaults: η = 3, K = 25.

    One episode's step (one row, ℓ2, unprojected iterates, a Gaussian-policy victim with d ≤ 7) runs in Python
    floats: the random start, ``gaussian_descend_row`` and â − a_t, the same IEEE operations as the array path,
    bit for bit (tests/test_mas_fast.py). Its cost per step: benchmarks/mas_cost.py (results of record in
    benchmarks/results/mas_cost_hopper.json).
    """

    name = "mas"

    def __init__(self, *, budget: float, spatial_p=2, steps: int = 25, step_size: float = 3.0,
                 project_each_step: bool = False, tol: float = 1e-4, random_start: bool = True,
                 init_radius: float | None = None, grad_mode: str = "autograd", fd_eps: float = 1e-3,
                 relative: bool = False, start_step: int = 0, seed: int | None = 0):
        super().__init__(budget=budget, spatial_p=spatial_p, relative=relative, start_step=start_step, seed=seed)
        set_gradient_options(self, steps=steps, step_size=step_size, tol=tol, random_start=random_start,
                             init_radius=init_radius, grad_mode=grad_mode, fd_eps=fd_eps)
        self.project_each_step = bool(project_each_step)
        self.last_iterations = 0

    def _cap(self, rows: np.ndarray) -> float:
        return float(self.effective_budget)  # the same for every row: the projection's scalar fast path

    def _perturb(self, victim, obs, actions, rows, sims):
        b = self.effective_budget
        a = np.asarray(actions, dtype=np.float64)
        f = grad = None
        if a.shape[0] == 1 and a.shape[1] and self.grad_mode == "autograd" and not self.project_each_step \
                and self.spatial_p == 2.0:  # one episode: in Python floats where the victim's gradient can
            f, grad = self._objective(victim, obs)
            row_terms = getattr(grad, "row_terms", None)
            terms = row_terms() if row_terms is not None else None
            if terms is not None:
                return self._perturb_row(terms, a, b)
        start = a
        if self.random_start:
            r0 = b if self.init_radius is None else self.init_radius * self.scale
            start = a + r0 * uniform_ball(a.shape[0], a.shape[1], self.spatial_p, self.rng)
        project = None
        if self.project_each_step:
            def project(x):
                return a + project_lp_ball_np(x - a, b, self.spatial_p)
        if f is None and grad is None:
            f, grad = self._objective(victim, obs)
        final, self.last_iterations = descend(f, start, steps=self.steps, step_size=self.step_size,
                                              mode=self.grad_mode, project=project, tol=self.tol,
                                              fd_eps=self.fd_eps, rng=self.rng, grad_np=grad)
        return final - a

    def _perturb_row(self, terms, a, b):
        """``_perturb`` for one row (ℓ2, unprojected iterates) in Python floats: ``uniform_ball``'s draws for the
        random start (the same normals and uniform, numpy's power for U^{1/d}), then ``gaussian_descend_row``
        from a + r0 · (z/‖z‖ · U^{1/d}), which returns â − a; bit for bit the array path."""
        a0 = a.tolist()[0]
        if not self.random_start:
            final, self.last_iterations = gaussian_descend_row(terms, a0, steps=self.steps,
                                                               step_size=self.step_size, tol=self.tol)
            return np.array([list(map(_sub, final, a0))])
        r0 = b if self.init_radius is None else self.init_radius * self.scale
        d, rng = len(a0), self.rng
        z = rng.standard_normal((1, d)).tolist()[0]
        u = self.__dict__.get("_u")  # U^{1/d} by numpy's power of a one-element array, as uniform_ball's
        if u is None:
            u = self._u = np.empty(1)
        u[0] = rng.random()  # the draw rng.random((1, 1)) makes (one next double)
        delta, self.last_iterations = gaussian_descend_row(terms, a0, steps=self.steps, step_size=self.step_size,
                                                           tol=self.tol, ball=(z, r0, (u ** (1.0 / d)).item()))
        return np.array([delta])

    def config(self):
        return {**super().config(), "steps": self.steps, "step_size": self.step_size,
                "project_each_step": self.project_each_step, "tol": self.tol, "random_start": self.random_start,
                "grad_mode": self.grad_mode}
