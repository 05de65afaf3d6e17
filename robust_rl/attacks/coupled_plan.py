"""Plan under a temporally coupled budget: the planner's candidates are made coupled-feasible before they are scored.

``CoupledPlan`` is ``PlanAttack`` with window H = 1 and budget b (the per-step cap), whose candidate sequences
X = (δ_t, …, δ_{t+L−1}) are then projected step by step onto the coupled set: δ_t onto B(0, b) ∩ B(δ_{t−1}, ε)
from the row's last executed δ (``CoupledAttack.prev``), and each later step onto the set around the candidate's
own previous step (``coupled.project_coupled``). So every scored rollout is one the threat allows, and the
executed first step passes ``CoupledAttack``'s own projection unchanged (up to rounding). ``coupled_plan(...)``
builds the pair: the planner inside the ``CoupledAttack`` that reads its bounds and previous δ's.
"""

from __future__ import annotations

import numpy as np

from robust_rl.attacks.coupled import CoupledAttack, project_coupled
from robust_rl.attacks.plan import PlanAttack

__all__ = ["CoupledPlan", "coupled_plan"]


class CoupledPlan(PlanAttack):
    """``PlanAttack`` (H = 1, budget b) whose candidates are projected onto the coupled set (module doc); its
    ``outer`` is the ``CoupledAttack`` that executes it."""

    outer: CoupledAttack | None = None

    def project(self, X: np.ndarray, rows: np.ndarray) -> np.ndarray:
        X = super().project(X, rows)
        outer = self.outer
        if outer is None:
            raise ValueError("CoupledPlan runs inside a CoupledAttack (use coupled_plan)")
        b, eps = outer.bounds
        m, c, length, d = X.shape
        prev = np.repeat(outer.prev[rows], c, axis=0)
        has = np.repeat(outer.has_prev[rows], c)
        out = np.empty_like(X)
        for k in range(length):
            step = project_coupled(X[:, :, k, :].reshape(m * c, d), prev, step_bound=b, coupling=eps,
                                   p=outer.spatial_p, has_prev=has)
            out[:, :, k, :] = step.reshape(m, c, d)
            prev, has = step, np.ones(m * c, dtype=bool)
        return out


def coupled_plan(*, coupling: float, step_bound: float, spatial_p=2, relative: bool = False, initial: str = "free",
                 seed: int | None = 0, **plan) -> CoupledAttack:
    """The coupled threat's plan attack: a ``CoupledPlan`` (``plan``: ``PlanAttack``'s options) inside a
    ``CoupledAttack`` with coupling ε = ``coupling`` and cap b = ``step_bound``."""
    inner = CoupledPlan(budget=step_bound, horizon=1, spatial_p=spatial_p, relative=relative, seed=seed, **plan)
    attack = CoupledAttack(attack=inner, budget=coupling, step_bound=step_bound, spatial_p=spatial_p,
                           relative=relative, initial=initial, seed=seed)
    inner.outer = attack
    return attack
