"""Random baseline: a perturbation of the per-step budget b in a uniformly random direction."""

from __future__ import annotations

import numpy as np

from robust_rl.attacks.base import Attack
from robust_rl.attacks.sampling import uniform_sphere


class RandomAttack(Attack):
    """δ_t = b · u_t with u_t uniform on the unit ℓ_{p_s} sphere, at every step.

    Norm: spatial ℓ_{p_s} (1, 2 or inf). Budget ``budget`` = b per step, env action units (or a fraction of
    the action box's ℓ_{p_s} diameter with ``relative=True``). Shapes: see ``Attack``.
    ``paper_code=True`` reproduces the released code instead: radius ~ U(0, b), direction from random
    integers normalised in ℓ1 (so its spent budget is smaller than b on average).
    """

    name = "random"

    def __init__(self, *, budget: float, spatial_p=2, relative: bool = False, paper_code: bool = False,
                 start_step: int = 0, seed: int | None = 0):
        super().__init__(budget=budget, spatial_p=spatial_p, relative=relative, start_step=start_step, seed=seed)
        self.paper_code = bool(paper_code)

    def _cap(self, rows: np.ndarray) -> float:
        return float(self.effective_budget)  # the same for every row: the projection's scalar fast path

    def _perturb(self, victim, obs, actions, rows, sims):
        m, d = actions.shape
        b = self.effective_budget
        if not self.paper_code:
            return b * uniform_sphere(m, d, self.spatial_p, self.rng)
        ints = self.rng.integers(-10, 11, (m, d)).astype(np.float64)
        ints[np.abs(ints).sum(-1) == 0, 0] = 1.0
        radius = self.rng.random((m, 1)) * b
        return radius * ints / np.abs(ints).sum(-1, keepdims=True)

    def config(self):
        return {**super().config(), "paper_code": self.paper_code}
