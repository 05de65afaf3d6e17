"""Universal perturbation: a state-independent δ, or a short periodic pattern of δ's, applied cyclically.

δ_t = B · scale · U[(t − start_step) mod P], where the unit pattern U (P, d) is normalised so that every
window of H consecutive steps — at every offset into the cycle, hence wherever a window starts — has

    ‖(‖U_{j}‖_{p_s})_{j in window}‖_{p_t} = max over offsets = 1.

So every window of the executed δ's stays inside the ℓ_{p_t} ball of radius B **by construction** (the
windowed threat model of LAS, docs/threat-model.md), whatever the alignment of windows and cycle. A constant δ
(P = 1) gets ‖δ‖_{p_s} = B / H^{1/p_t}. The pattern gives only the shape; the budget sets the size, so the
same pattern serves several budgets. Zero cost per step: no look-ahead, no victim gradients.

Fit a pattern against a victim with ``robust_rl.eval.universal_fit.fit_universal`` (CEM on training seeds
disjoint from the evaluation seeds; the fit's record goes into ``config()["fit"]``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from robust_rl.attacks.base import Attack, check_positive_int
from robust_rl.attacks.projections import norm_name, norm_order
from robust_rl.errors import UserError


def window_norms(norms: np.ndarray, horizon: int, temporal_p: float) -> np.ndarray:
    """Temporal norms of every cyclic window of ``horizon`` consecutive entries of the per-step norms.

    ``norms``: (..., P) per-step spatial norms of a periodic pattern. Returns (..., P): entry o is the
    ℓ_{p_t} norm of norms[(o + j) mod P] for j < horizon (the window that starts at cycle offset o)."""
    norms = np.asarray(norms, dtype=np.float64)
    period = norms.shape[-1]
    idx = (np.arange(period)[:, None] + np.arange(horizon)[None, :]) % period  # (P, H)
    win = norms[..., idx]  # (..., P, H)
    if temporal_p == 1.0:
        return win.sum(-1)
    return np.sqrt((win * win).sum(-1))


def unit_pattern(pattern: Any, horizon: int, spatial_p: float, temporal_p: float) -> np.ndarray:
    """``pattern`` (P, d) or (d,) rescaled so that its largest cyclic window norm is 1 (zeros stay zeros)."""
    u = np.asarray(pattern, dtype=np.float64)
    if u.ndim == 1:
        u = u[None, :]
    if u.ndim != 2 or u.shape[0] < 1 or u.shape[1] < 1:
        raise UserError(f"pattern must have shape (P, d) with P, d >= 1, got {np.shape(pattern)}")
    if not np.isfinite(u).all():
        raise UserError("pattern contains NaN or inf; give finite δ's")
    norms = np.linalg.norm(u, ord=spatial_p, axis=-1)
    worst = float(window_norms(norms, horizon, temporal_p).max())
    return u / worst if worst > 0 else np.zeros_like(u)


class UniversalAttack(Attack):
    """A fixed δ pattern (P, d), cycled from ``start_step``; every H-step window spends exactly ≤ B.

    ``pattern``: the shape of the δ's in env action units (any scale: it is normalised, see the module
    doc). ``budget``: window budget B; ``horizon``: H; ``spatial_p``/``temporal_p``: the window's norms.
    ``relative=True`` reads B as a fraction of the action box's ℓ_{p_s} diameter. ``fit``: the record of
    how the pattern was found (fit seeds, score, options), kept in ``config()``.
    """

    name = "universal"

    def __init__(self, *, budget: float, pattern: Any, horizon: int = 5, spatial_p=2, temporal_p=2,
                 relative: bool = False, start_step: int = 0, seed: int | None = 0,
                 fit: dict[str, Any] | None = None):
        super().__init__(budget=budget, spatial_p=spatial_p, relative=relative, start_step=start_step, seed=seed)
        self.horizon = check_positive_int(horizon, "horizon")
        self.temporal_p = norm_order(temporal_p)
        if self.temporal_p not in (1.0, 2.0):
            raise UserError(f"temporal norm must be l1 or l2, got {temporal_p!r}")
        self.unit = unit_pattern(pattern, self.horizon, self.spatial_p, self.temporal_p)
        self.period = int(self.unit.shape[0])
        self.unit_norms = np.linalg.norm(self.unit, ord=self.spatial_p, axis=-1)
        self.fit = dict(fit or {})

    def _on_reset(self) -> None:
        if self.unit.shape[1] != self.action_dim:
            raise UserError(f"universal pattern has {self.unit.shape[1]} action dimensions, the env has "
                             f"{self.action_dim}; fit the pattern on this env")

    @property
    def pattern(self) -> np.ndarray:
        """The executed δ's of one cycle, (P, d), absolute units (needs ``reset`` first when relative)."""
        return self.budget * self.scale * self.unit

    def _index(self, rows: np.ndarray) -> np.ndarray:
        return (self.t[rows] - self.start_step) % self.period

    def _cap(self, rows: np.ndarray) -> np.ndarray:
        # the pattern's own norm (with a hair of slack so that rounding never rescales it)
        return self.budget * self.scale * self.unit_norms[self._index(rows)] * (1.0 + 1e-12)

    def _perturb(self, victim, obs, actions, rows, sims):
        return (self.budget * self.scale) * self.unit[self._index(rows)]

    def config(self) -> dict[str, Any]:
        return {**super().config(), "horizon": self.horizon, "temporal": norm_name(self.temporal_p),
                "period": self.period, "pattern": self.unit.tolist(), "fit": self.fit}


def universal_tail_value(rewards) -> np.ndarray:
    """The universal pattern's return-to-go by episode step, from its reward traces on fit episodes.

    ``rewards``: one 1-D array of per-step rewards per episode (the pattern applied from step 0). Returns V
    (T,), T the longest episode: V[t] = the mean, over the episodes still running at step t, of their
    undiscounted return from step t on. Give it to ``PlanAttack(tail_value=V, tail_policy="universal")``:
    a candidate still running at the end of its rollout, at episode step t, is scored Σ r + V[t] (0 past T).
    This is the value of the policy its tail follows (the universal pattern), where the victim's critic is
    the value of the *unattacked* policy: it sees no further than the critic's training did."""
    traces = [np.asarray(r, dtype=np.float64).reshape(-1) for r in rewards]
    if not traces or any(r.size == 0 or not np.isfinite(r).all() for r in traces):
        raise UserError("rewards must be one or more non-empty finite per-step reward traces")
    T = max(r.size for r in traces)
    total, count = np.zeros(T), np.zeros(T)
    for r in traces:
        togo = np.cumsum(r[::-1])[::-1]
        total[:r.size] += togo
        count[:r.size] += 1
    return total / count
