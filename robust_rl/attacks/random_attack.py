"""Random baseline: a perturbation of the per-step budget b in a uniformly random direction."""

from __future__ import annotations

import numpy as np

from robust_rl.attacks.base import Attack
from robust_rl.attacks.sampling import uniform_sphere
from robust_rl.errors import UserError

RADII = ("full", "uniform")


class RandomAttack(Attack):
    """δ_t = b · u_t with u_t uniform on the unit ℓ_{p_s} sphere, at every step.

    Norm: spatial ℓ_{p_s} (1, 2 or inf). Budget ``budget`` = b per step, env action units (or a fraction of
    the action box's ℓ_{p_s} diameter with ``relative=True``). Shapes: see ``Attack``.
    ``paper_code=True`` reproduces the released code instead: radius ~ U(0, b), direction from random
    integers normalised in ℓ1 (so its spent budget is smaller than b on average).

    ``hold=True`` draws one δ per episode (per row, at its episode start) and holds it to the episode's end:
    a random *constant* bias, the universal perturbation's family without the fit. ``radius``: ``"full"``
    (‖δ‖ = b) or ``"uniform"`` (‖δ‖ = ρ · b, ρ ~ U(0, 1) per episode: every smaller budget too). A constant
    δ of norm ≤ b fits every window of the threat model whose per-step cap is b (b = B / H^{1/p_t}), so as a
    training adversary it spans the window budgets up to B. Hardening against it is domain randomisation of
    actuator offsets.
    """

    name = "random"

    def __init__(self, *, budget: float, spatial_p=2, relative: bool = False, paper_code: bool = False,
                 hold: bool = False, radius: str = "full", start_step: int = 0, seed: int | None = 0):
        super().__init__(budget=budget, spatial_p=spatial_p, relative=relative, start_step=start_step, seed=seed)
        self.paper_code = bool(paper_code)
        self.hold = bool(hold)
        if radius not in RADII:
            raise UserError(f"radius must be one of {', '.join(RADII)}, got {radius!r}")
        if radius != "full" and not self.hold:
            raise UserError(f"radius={radius!r} is an option of hold=True (a constant δ per episode); "
                             "drop it or set hold=True")
        if self.hold and self.paper_code:
            raise UserError("hold=True and paper_code=True do not combine: the released code redraws every step")
        self.radius = radius
        self._held = np.zeros((0, 0))  # (n_envs, d) unit-budget δ per row, hold=True only

    def _on_reset(self) -> None:
        self._held = np.zeros((self.n_envs, self.action_dim))

    def _on_episode_start(self, rows: np.ndarray) -> None:
        if not self.hold or rows.size == 0:
            return
        u = uniform_sphere(rows.size, self.action_dim, self.spatial_p, self.rng)
        if self.radius == "uniform":
            u = u * self.rng.random((rows.size, 1))
        self._held[rows] = u

    def _cap(self, rows: np.ndarray) -> float:
        return float(self.effective_budget)  # the same for every row: the projection's scalar fast path

    def _perturb(self, victim, obs, actions, rows, sims):
        m, d = actions.shape
        b = self.effective_budget
        if self.hold:
            return b * self._held[rows]
        if not self.paper_code:
            return b * uniform_sphere(m, d, self.spatial_p, self.rng)
        ints = self.rng.integers(-10, 11, (m, d)).astype(np.float64)
        ints[np.abs(ints).sum(-1) == 0, 0] = 1.0
        radius = self.rng.random((m, 1)) * b
        return radius * ints / np.abs(ints).sum(-1, keepdims=True)

    def config(self):
        out = {**super().config(), "paper_code": self.paper_code}
        if self.hold:
            out.update(hold=True, radius=self.radius)
        return out
