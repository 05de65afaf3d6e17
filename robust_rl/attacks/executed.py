"""Threats that set the executed action (takeover, mixing, actuator faults) as a δ for the ``Attack`` machinery.

The evaluator (``robust_rl.eval.evaluate``), the in-loop training wrapper and ``robust_rl.attacks.wrapper``
all execute ``clip(a + δ, low, high)`` cast to the action space's dtype. A threat that *replaces* the agent's
action by a target x (the adversary's ā, a mix, a stuck command) is the δ with fl(a + δ) = x:
``reach(a, x)``. ``TargetAttack`` is the base of those threats: a subclass gives the target executed action
per row (``_target``) and the base turns it into that δ, so every threat kind runs through the same
``Attack.perturb``/``evaluate`` path, and the wrapper's episodes are the evaluator's.

Exactness. The target is rounded to the env's action dtype first (float32 for gymnasium's Box envs: what the
env receives anyway), then δ = x − a with at most two one-ulp corrections. The env then receives x exactly
(tested): rounding a + δ to float32 lands on x whenever |x| > 2^-28 |a| or x = 0 — the only misses are nonzero
targets below ~4e-9 · |a|, where the additive form cannot express x (an executed action of order 1e-9
where it should be 1e-10). Targets are taken inside the box, so the evaluator's clip never changes them.

Randomness. Each row (parallel episode slot) draws from its own generator,
``default_rng(SeedSequence([seed, row]))``, created at ``reset``: a row's draws depend only on the seed, the
row and the steps that row took, never on the other rows — so a single-env wrapper (``row=i``) replays
the evaluator's slot i draw for draw.

Budgets: ``budget`` is the threat's scalar severity (α for takeover and mixing, the fault's severity for
faults; see each class); ``spatial_p`` only labels the evaluator's spent-δ statistics (ℓ2 of δ = x − a).
The base's projection cannot change δ here: the per-step cap is δ's own norm (a hair of slack above it).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from robust_rl.attacks.base import Attack
from robust_rl.errors import UserError

_CAP_SLACK = 1.0 + 1e-9


def check_fraction(value: Any, name: str, *, open_top: bool = False) -> float:
    """A number in [0, 1] (or [0, 1) with ``open_top``), else a one-line ``UserError``."""
    if isinstance(value, bool):
        raise UserError(f"{name} must be a number in [0, 1], got {value!r}")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise UserError(f"{name} must be a number in [0, 1], got {value!r}") from None
    if not (0.0 <= x <= 1.0) or (open_top and x == 1.0):
        raise UserError(f"{name} must be in [0, 1{')' if open_top else ']'}, got {value!r}")
    return x


def reach(actions: np.ndarray, target: np.ndarray) -> np.ndarray:
    """δ with fl(actions + δ) = target wherever some float64 δ gives it (else the nearest miss, one ulp off).

    δ = target − actions, then up to two one-ulp steps of δ towards the target where a + δ missed. Where
    ``target == actions``, δ is exactly 0."""
    a = np.asarray(actions, dtype=np.float64)
    x = np.asarray(target, dtype=np.float64)
    delta = x - a
    for _ in range(2):
        got = a + delta
        miss = got != x
        if not miss.any():
            break
        step = np.nextafter(delta, np.where(got < x, np.inf, -np.inf))
        better = np.abs((a + step) - x) < np.abs(got - x)
        delta = np.where(miss & better, step, delta)
    return delta


def row_generators(seed: int | None, rows: int) -> list[np.random.Generator]:
    """One generator per row: ``default_rng(SeedSequence([seed, row]))`` (seed None reads as 0)."""
    base = 0 if seed is None else int(seed)
    return [np.random.default_rng(np.random.SeedSequence([base, r])) for r in range(int(rows))]


def check_actuators(actuators: Any, d: int, who: str) -> np.ndarray:
    """Sorted unique actuator indices in 0..d−1 (None: all of them), else a one-line ``UserError``."""
    if actuators is None:
        return np.arange(d)
    items = [actuators] if isinstance(actuators, (int, np.integer)) and not isinstance(actuators, bool) \
        else list(actuators)
    if not items or any(isinstance(i, bool) or not isinstance(i, (int, np.integer)) for i in items):
        raise UserError(f"{who}: actuators must be an index or a list of indices in 0..{d - 1}, got {actuators!r}")
    idx = sorted({int(i) for i in items})
    if idx[0] < 0 or idx[-1] >= d:
        raise UserError(f"{who}: actuator index {idx[0] if idx[0] < 0 else idx[-1]} is out of range; "
                        f"this env has {d} actuators (0..{d - 1})")
    return np.asarray(idx, dtype=np.int64)


class TargetAttack(Attack):
    """Base of the threats that set the executed action: subclasses implement ``_target``.

    ``_target(obs, actions, rows) -> x`` (m, d): the executed action wanted now for each row, in env units
    (``self.t[rows]`` is each row's episode step; ``self.rngs[r]`` row r's generator; ``self.clip(a)`` the
    agent's action as the env would execute it). The base rounds x into the box and the env's dtype and
    returns ``reach(actions, x)``. Rows before ``start_step`` get δ = 0 (the ``Attack`` base).
    After each step, ``self.last_target`` (n_envs, d) holds each row's last target (NaN before the first)."""

    def __init__(self, *, budget: float, start_step: int = 0, seed: int | None = 0):
        super().__init__(budget=budget, spatial_p=2, relative=False, start_step=start_step, seed=seed)
        self.dtype = np.dtype(np.float64)
        self._norms = np.zeros(0)

    def reset(self, n_envs: int, action_space) -> None:
        self.dtype = np.dtype(getattr(action_space, "dtype", np.float64))
        super().reset(n_envs, action_space)

    def _on_reset(self) -> None:
        self.rngs = row_generators(self.seed, self.n_envs)
        self.last_target = np.full((self.n_envs, self.action_dim), np.nan)

    def clip(self, actions: np.ndarray) -> np.ndarray:
        return np.clip(actions, self.low, self.high)

    def _perturb(self, victim, obs, actions, rows, sims):
        x = np.clip(np.asarray(self._target(obs, actions, rows), dtype=np.float64), self.low, self.high)
        if x.shape != actions.shape:
            raise ValueError(f"{type(self).__name__}._target returned shape {x.shape}, expected {actions.shape}")
        if not np.isfinite(x).all():
            raise UserError(f"{self.name}: the target executed action is not finite ({x.tolist()}); check the "
                            "adversary's outputs")
        if self.dtype != np.float64:  # what the env receives: round in its dtype, keep inside the box
            kept = x == actions  # entries left to the agent: δ stays exactly 0 (the env rounds a as ever)
            rounded = np.clip(x.astype(self.dtype).astype(np.float64), self.low, self.high)
            x = rounded if not kept.any() else np.where(kept, x, rounded)
        self.last_target[rows] = x
        delta = reach(actions, x)
        self._norms = np.sqrt((delta * delta).sum(-1)) * _CAP_SLACK
        return delta

    def _target(self, obs: np.ndarray, actions: np.ndarray, rows: np.ndarray) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    def _cap(self, rows: np.ndarray) -> np.ndarray:
        return self._norms  # δ's own norm, with slack: the base's projection leaves δ bit for bit

    def config(self) -> dict[str, Any]:
        out = super().config()
        for key in ("spatial", "relative"):  # δ is not norm-bounded here; the budget is the threat's severity
            out.pop(key, None)
        return out
