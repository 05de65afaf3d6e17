"""The closed-form gradient of a diagonal Gaussian policy's density or log-density w.r.t. the action (the
surrogate ``GaussianPolicyVictim.grad_fn`` returns), batched over rows, with one row's terms as Python floats
for the attacks' one-episode descent (``robust_rl.attacks.gradients.gaussian_descend_row``)."""

from __future__ import annotations

import numpy as np


class GaussianGrad:
    """``∇_a`` of a diagonal Gaussian's density (``density=True``) or log-density at ``a`` (m, d) -> (m, d):
    ∇ log p = −(a − μ)/σ², ∇ p = p ∇ log p with p = exp(const − ½ Σ (a − μ)²/σ²).
    ``row_terms()`` gives one row's terms as Python floats, for a descent that does the same IEEE operations in
    the same order as this class on arrays (the one-episode path, a fraction of numpy's per-call cost on tiny
    arrays), or None where that is not implemented (several rows; d > ``ROW_MAX_DIM``)."""

    ROW_MAX_DIM = 7  # numpy sums d < 8 values in sequence (pairwise beyond): the row's sum repeats that order

    __slots__ = ("mean", "inv_var", "const", "density", "rows")

    def __init__(self, mean, inv_var, const, rows, density: bool):
        self.mean, self.inv_var, self.const = mean, inv_var, const
        self.rows, self.density = rows, bool(density)

    def __call__(self, a: np.ndarray) -> np.ndarray:
        diff = a - self.mean
        g = -diff * self.inv_var  # ∇ log p
        if self.density:  # ∇ p = p ∇ log p
            g *= _exp(self.const - 0.5 * _sum(diff * diff * self.inv_var, axis=-1))[:, None]
        return g

    @classmethod
    def row_constants(cls, inv_var, const, density: bool) -> tuple | None:
        """(1/σ², const) of one row as Python floats, or None (not one row of at most ROW_MAX_DIM)."""
        if type(inv_var) is not np.ndarray or inv_var.ndim != 2 or inv_var.shape[0] != 1 \
                or not 1 <= inv_var.shape[1] <= cls.ROW_MAX_DIM or (density and np.shape(const) != (1,)):
            return None
        return inv_var[0].tolist(), float(const[0]) if density else 0.0

    def row_terms(self) -> tuple | None:
        """(μ, 1/σ², const, density) of a single row as Python floats (lists of d), for the one-episode descent
        ``robust_rl.attacks.gradients.gaussian_descend_row``; None for several rows or d > ``ROW_MAX_DIM``."""
        mean = self.mean
        if self.rows is None or type(mean) is not np.ndarray or mean.shape != self.inv_var.shape:
            return None
        iv, c = self.rows
        return mean.tolist()[0], iv, c, self.density


_exp, _sum = np.exp, np.add.reduce
