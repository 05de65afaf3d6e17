"""Temporally coupled budgets (GRAD, Liang et al., ICLR 2024): ‖δ_t‖_p ≤ b and ‖δ_t − δ_{t−1}‖_p ≤ ε.

``project_coupled`` is the Euclidean projection of proposals δ_t onto the intersection of the per-step ball
B(0, b) and the coupling ball B(δ_{t−1}, ε), batched over rows; ``CoupledAttack`` applies it to the δ of any
other ``Attack`` (the inner attack proposes, the coupling projects).

p = 2 (two Euclidean balls, closed form): a feasible proposal comes back unchanged, bit for bit. Otherwise
the projection onto one ball is the answer when it lies in the other; else both constraints are active and
the answer lies on the (d−2)-sphere where the spheres meet — in the plane of x and c = δ_{t−1}, at
s₀ = (b² − ε² + ‖c‖²) / (2‖c‖) along c/‖c‖ and ρ = √(b² − s₀²) along x's component orthogonal to c (KKT:
y ∈ span(x, c)). p = inf: the balls are boxes, the intersection is the box [max(−b, c − ε), min(b, c + ε)]
per coordinate, and the projection clips to it. p = 1 is not supported.

Strict feasibility: a moved point is computed with radii shrunk by a relative 1e-12, so rounding never puts
it outside either ball (its distance to the exact projection is at most 1e-12 · max(b, ε)); where ε is so
small next to b that even that fails, the previous δ (feasible) is returned. Norms are √Σx² (p = 2) and
max|x| (p = inf), the same computation the checks use.

Units: env action units (``relative=True``: fractions of the box's ℓp diameter, for both b and ε).
``budget`` is ε (the grid of a coupled threat file); ``step_bound`` is b.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from robust_rl.attacks.base import Attack, check_budget
from robust_rl.attacks.projections import norm_name, norm_order
from robust_rl.errors import UserError

MARGIN = 1e-12
INITIAL = ("free", "zero")


def _norm(x: np.ndarray, p: float) -> np.ndarray:
    return np.sqrt((x * x).sum(-1)) if p == 2.0 else np.abs(x).max(-1, initial=0.0)


def _radius(value, m: int, name: str) -> np.ndarray:
    r = np.broadcast_to(np.asarray(value, dtype=np.float64), (m,)).copy()
    if not (np.isfinite(r).all() and (r >= 0).all()):
        raise UserError(f"{name} must be finite and >= 0, got {value!r}")
    return r


def feasible(x, prev, *, step_bound, coupling, p=2, has_prev=None) -> np.ndarray:
    """Rows (m,) of ``x`` inside B(0, b) ∩ B(prev, ε) (rows without ``has_prev``: inside B(0, b) only)."""
    x, prev = np.asarray(x, dtype=np.float64), np.asarray(prev, dtype=np.float64)
    p = norm_order(p)
    m = x.shape[0]
    b, e = _radius(step_bound, m, "step_bound"), _radius(coupling, m, "coupling")
    has = np.ones(m, dtype=bool) if has_prev is None else np.asarray(has_prev, dtype=bool)
    return (_norm(x, p) <= b) & (~has | (_norm(x - prev, p) <= e))


def _orthogonal(u: np.ndarray) -> np.ndarray:
    """A unit vector orthogonal to each unit row of ``u`` (for x parallel to c: every such direction ties)."""
    j = np.argmin(np.abs(u), axis=-1)
    w = -u * u[np.arange(len(u)), j][:, None]
    w[np.arange(len(u)), j] += 1.0
    return w / np.sqrt((w * w).sum(-1, keepdims=True))


def _project_l2(x, c, b, e, has):
    y = x.copy()
    bs, es = b * (1.0 - MARGIN), e * (1.0 - MARGIN)
    nx = _norm(x, 2.0)
    ya = x * np.where(nx > bs, bs / np.where(nx > 0, nx, 1.0), 1.0)[:, None]  # onto B(0, b)
    done = ~has
    y[done] = ya[done]
    take_a = has & (_norm(ya - c, 2.0) <= es)
    y[take_a] = ya[take_a]
    done |= take_a
    v = x - c
    nv = _norm(v, 2.0)
    yb = c + v * np.where(nv > es, es / np.where(nv > 0, nv, 1.0), 1.0)[:, None]  # onto B(c, ε)
    take_b = ~done & (_norm(yb, 2.0) <= bs)
    y[take_b] = yb[take_b]
    done |= take_b
    rim = np.nonzero(~done)[0]
    if rim.size:  # both active: the nearest point of the spheres' intersection, in the plane of x and c
        cr, xr = c[rim], x[rim]
        n = _norm(cr, 2.0)
        u = cr / n[:, None]
        s0 = (bs[rim] ** 2 - es[rim] ** 2 + n * n) / (2.0 * n)
        rho = np.sqrt(np.maximum(bs[rim] ** 2 - s0 * s0, 0.0))
        perp = xr - (xr * u).sum(-1, keepdims=True) * u
        npp = _norm(perp, 2.0)
        tiny = npp <= 1e-300
        w = perp / np.where(tiny, 1.0, npp)[:, None]
        if tiny.any():
            w[tiny] = _orthogonal(u[tiny])
        y[rim] = s0[:, None] * u + rho[:, None] * w
    return y


def project_coupled(x, prev, *, step_bound, coupling, p=2, has_prev=None) -> np.ndarray:
    """Euclidean projection of each row of ``x`` (m, d) onto B(0, b) ∩ B(prev, ε) (module doc).

    ``prev`` (m, d): δ_{t−1} per row; ``has_prev`` (m,) bool: rows with a previous δ (others: B(0, b) only;
    default all). ``step_bound`` b and ``coupling`` ε: numbers or (m,) arrays. ``p``: 2 or inf. A row whose
    previous δ is farther than b + ε from 0 has an empty intersection: ``UserError``."""
    p = norm_order(p)
    if p == 1.0:
        raise UserError("coupled budgets support p = 2 or inf, not l1")
    x, c = np.asarray(x, dtype=np.float64), np.asarray(prev, dtype=np.float64)
    if x.ndim != 2 or c.shape != x.shape:
        raise ValueError(f"x and prev must both have shape (m, d), got {x.shape} and {c.shape}")
    if not (np.isfinite(x).all() and np.isfinite(c).all()):
        raise ValueError("input to project_coupled contains NaN or inf; check the inner attack's δ")
    m = x.shape[0]
    b, e = _radius(step_bound, m, "step_bound"), _radius(coupling, m, "coupling")
    has = np.ones(m, dtype=bool) if has_prev is None else np.asarray(has_prev, dtype=bool).reshape(m)
    empty = has & (_norm(c, p) > b + e)
    if empty.any():
        raise UserError(f"previous δ {c[empty][0].tolist()} is farther than b + ε = {float((b + e)[empty][0]):g} "
                        "from 0: no δ meets both bounds")
    ok = feasible(x, c, step_bound=b, coupling=e, p=p, has_prev=has)
    if ok.all():
        return x.copy()
    if p == math.inf:
        es = (e * (1.0 - MARGIN))[:, None]
        lo = np.where(has[:, None], np.maximum(-b[:, None], c - es), -b[:, None])
        hi = np.where(has[:, None], np.minimum(b[:, None], c + es), b[:, None])
        y = np.clip(x, lo, np.maximum(lo, hi))
    else:
        y = _project_l2(x, c, b, e, has)
    y[ok] = x[ok]
    bad = ~feasible(y, c, step_bound=b, coupling=e, p=p, has_prev=has)
    if bad.any():  # degenerate (ε ≲ 1e-12 b): the previous δ is feasible; keep it
        y[bad] = np.where(has[bad][:, None], c[bad], 0.0)
    return y


class CoupledAttack(Attack):
    """Any attack's δ held to a temporally coupled budget: ‖δ_t‖_p ≤ b and ‖δ_t − δ_{t−1}‖_p ≤ ε.

    ``attack``: the inner attack (it proposes δ_t with its own budget and rules; give it per-step cap b);
    ``budget``: ε; ``step_bound``: b; ``spatial_p``: 2 or inf; ``initial``: ``"free"`` (GRAD: the episode's
    first step is bound by b only) or ``"zero"`` (δ_{−1} = 0: the first step within ε too). δ_{t−1} is the
    δ this attack returned at the row's previous step (0 on steps the inner attack leaves alone). The inner
    attack's own accounting (e.g. a window budget) is charged for its proposal, not for the projected δ; the
    threat model of this attack is (b, ε). Shapes and units: see ``Attack``."""

    name = "coupled"

    def __init__(self, *, attack: Attack, budget: float, step_bound: float, spatial_p=2, relative: bool = False,
                 initial: str = "free", seed: int | None = 0):
        if not isinstance(attack, Attack):
            raise UserError(f"coupled needs an inner Attack to couple, got {type(attack).__name__}")
        super().__init__(budget=budget, spatial_p=spatial_p, relative=relative, seed=seed)
        if self.spatial_p == 1.0:
            raise UserError("coupled budgets support spatial l2 or linf, not l1")
        self.step_bound = check_budget(step_bound, "step_bound")
        if initial not in INITIAL:
            raise UserError(f"initial must be one of {', '.join(INITIAL)}, got {initial!r}")
        self.inner, self.initial = attack, initial
        self.needs_simulators = attack.needs_simulators
        self._resetting = False

    # the evaluator sets ``deterministic`` and reads ``virtual_steps``: the inner attack's
    @property
    def deterministic(self):
        return getattr(self.inner, "deterministic", True)

    @deterministic.setter
    def deterministic(self, value):
        self.inner.deterministic = value

    @property
    def virtual_steps(self) -> int:
        return int(getattr(self.inner, "virtual_steps", 0))

    def reset(self, n_envs: int, action_space) -> None:
        self.inner.reset(n_envs, action_space)  # (starts the inner attack's episodes itself)
        self._resetting = True
        try:
            super().reset(n_envs, action_space)
        finally:
            self._resetting = False

    def _on_reset(self) -> None:
        self.prev = np.zeros((self.n_envs, self.action_dim))
        self.has_prev = np.zeros(self.n_envs, dtype=bool)

    def _on_episode_start(self, rows):
        if not self._resetting:
            self.inner.episode_start(rows)
        self.prev[rows] = 0.0
        self.has_prev[rows] = self.initial == "zero"

    @property
    def bounds(self) -> tuple[float, float]:
        """(b, ε) in absolute units."""
        return self.step_bound * self.scale, self.budget * self.scale

    def _cap(self, rows):
        return float(self.bounds[0])

    def _perturb(self, victim, obs, actions, rows, sims):
        raw = self.inner.perturb(victim, obs, actions, rows=rows, sims=sims)
        b, e = self.bounds
        return project_coupled(raw, self.prev[rows], step_bound=b, coupling=e, p=self.spatial_p,
                               has_prev=self.has_prev[rows])

    def _charge(self, rows, delta):
        self.prev[rows] = delta
        self.has_prev[rows] = True

    def config(self) -> dict[str, Any]:
        return {**super().config(), "coupling": self.budget, "step_bound": self.step_bound,
                "spatial": norm_name(self.spatial_p), "initial": self.initial, "inner": self.inner.config()}
