"""The small base every attack shares (Foolbox habit): ``perturb`` is final and always projects.

Units and shapes. δ lives in the env's action units. Batched over N parallel episodes ("rows"); each call
passes the rows attacked now (``rows``, indices into 0..N-1) with their observations ``obs`` (m, obs_dim)
and the victim's nominal actions ``actions`` (m, d). ``perturb`` returns δ (m, d), already projected onto
the attack's per-step cap (MAS/random: the ℓ_{p_s} ball of radius b; LAS: its remaining window budget) —
the base projects again and checks finiteness whatever the subclass did. The executed action is
``clip(actions + δ, low, high)`` (see ``apply``); the budget is charged for the projected δ.

Budgets are absolute (env action units) by default; ``relative=True`` reads ``budget`` as a fraction of
the action box's diameter in the spatial norm, ‖high − low‖_{p_s}. Budgets beyond the box saturate
(``effective_budget``): at most the diameter per step, diameter · H^{1/p_t} per window.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from robust_rl.attacks.projections import norm_name, norm_order, project_lp_ball_np
from robust_rl.errors import UserError, short


def check_budget(value: float, name: str = "budget") -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise UserError(f"{name} must be a number, got {value!r}") from None
    if math.isnan(value) or math.isinf(value):
        raise UserError(f"{name} must be finite, got {value}; pass a non-negative number such as 4")
    if value < 0:
        raise UserError(f"{name} must be >= 0, got {value}; pass a non-negative number such as 4")
    return value


def check_positive_int(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or int(value) < 1:
        raise UserError(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)


def apply(actions: np.ndarray, delta: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """The executed action: clip(a + δ, low, high)."""
    return np.clip(actions + delta, low, high)


def check_actions(actions: np.ndarray, agent: str, where: Callable[[int], tuple[int, int]]) -> None:
    """Raise ``UserError`` (one line) when a nominal action is NaN or infinite, before anything uses it.

    ``where(i)`` -> (episode step, episode seed) of row i, asked only on failure (the check itself is one
    ``isfinite`` per step). A NaN action is not an attack's fault: left alone, clipping passes it to the env,
    which scores it (LunarLander: about −900 clean), and a gradient attack then reports its own iterate as
    non-finite."""
    finite = np.isfinite(actions)
    if finite.all():
        return
    i = int(np.nonzero(~finite.reshape(len(finite), -1).all(axis=1))[0][0])
    step, seed = where(i)
    raise UserError(f"agent {agent!r} produced a non-finite action at step {int(step)} of episode seed {int(seed)}: "
                    f"{short(np.asarray(actions[i]).tolist())}; its policy outputs NaN or inf there (NaN weights, "
                    "or activations that overflow): fix the model, it cannot be evaluated")


class Attack(ABC):
    """Base class. Subclasses implement ``_perturb`` and ``_cap``; they may override the episode hooks."""

    name: str = "attack"
    needs_simulators: bool = False

    def __init__(self, *, budget: float, spatial_p: float | int | str = 2, relative: bool = False,
                 start_step: int = 0, seed: int | None = 0):
        self.budget = check_budget(budget)
        self.spatial_p = norm_order(spatial_p)
        self.relative = bool(relative)
        if isinstance(start_step, bool) or not isinstance(start_step, (int, np.integer)) or start_step < 0:
            raise UserError(f"start_step must be an integer >= 0, got {start_step!r}")
        self.start_step = int(start_step)
        self.seed = seed
        self.rng = np.random.default_rng(0 if seed is None else int(seed))  # every draw of the attack
        self.scale = 1.0  # absolute budget units per unit of ``budget``
        self.n_envs = 0
        self.t = np.zeros(0, dtype=np.int64)

    # -- episode bookkeeping ------------------------------------------------------------------------------
    def reset(self, n_envs: int, action_space) -> None:
        """Start N fresh episodes (call once per batch, before the first ``perturb``)."""
        low, high = np.asarray(action_space.low, np.float64), np.asarray(action_space.high, np.float64)
        if not (np.isfinite(low).all() and np.isfinite(high).all()):
            raise UserError(f"{self.name} needs a bounded action box; got low={low}, high={high}")
        self.low, self.high = low, high
        self.action_dim = int(low.size)
        diameter = float(np.linalg.norm(high - low, ord=self.spatial_p))
        self.scale = diameter if self.relative else 1.0
        self.max_budget = self._saturation(diameter)
        self.n_envs = int(n_envs)
        self.t = np.zeros(self.n_envs, dtype=np.int64)
        self._on_reset()
        self.episode_start(np.arange(self.n_envs))

    def episode_start(self, rows: np.ndarray) -> None:
        """Rows whose episode (re)starts: fresh windows, step counters back to 0."""
        rows = np.asarray(rows, dtype=np.int64)
        self.t[rows] = 0
        self._on_episode_start(rows)

    def _saturation(self, diameter: float) -> float:
        """The largest budget (absolute units) that can still change what is executed. a and clip(a + δ) both
        lie in the box, so no executed change exceeds its diameter ‖high − low‖_{p_s} per step: a larger
        per-step budget is the same attack. Windowed attacks (``horizon`` H and ``temporal_p`` set) saturate
        at diameter · H^{1/p_t}, every step of the window at the diameter."""
        horizon, temporal_p = getattr(self, "horizon", None), getattr(self, "temporal_p", None)
        if horizon is None or temporal_p is None:
            return diameter
        return diameter if temporal_p == math.inf else diameter * float(horizon) ** (1.0 / temporal_p)

    @property
    def effective_budget(self) -> float:
        """``budget`` in absolute units, saturated at the box (see ``_saturation``): budgets beyond the box
        give the same attack as the saturation value, and no iterate grows without bound."""
        return min(self.budget * self.scale, getattr(self, "max_budget", math.inf))

    def _on_reset(self) -> None:
        pass

    def _on_episode_start(self, rows: np.ndarray) -> None:
        pass

    # -- the attack ---------------------------------------------------------------------------------------
    def perturb(self, victim, obs: np.ndarray, actions: np.ndarray, *, rows: np.ndarray | None = None,
                sims=None) -> np.ndarray:
        """δ for the attacked rows (final: projects onto the per-step cap and charges the budget)."""
        actions = np.asarray(actions, dtype=np.float64)
        if rows is None:
            rows = np.arange(actions.shape[0])
        elif type(rows) is not np.ndarray or rows.dtype != np.int64:
            rows = np.asarray(rows, dtype=np.int64)
        if self.n_envs == 0:
            raise ValueError(f"call {type(self).__name__}.reset(n_envs, action_space) before perturb()")
        if actions.shape != (rows.size, self.action_dim):
            raise ValueError(f"actions must have shape ({rows.size}, {self.action_dim}), got {actions.shape}")
        if self.needs_simulators and sims is None:
            raise ValueError(f"{self.name} needs the envs for its look-ahead (pass sims=...)")
        if self.start_step == 0:  # step counters are >= 0: every row is live (the common case, no arrays)
            live, every = None, rows.size > 0
        else:
            live = self.t[rows] >= self.start_step
            every = bool(live.size) and bool(live.all())
        delta = None if every else np.zeros_like(actions)
        if every or (live is not None and live.any()):
            idx = slice(None) if every else np.nonzero(live)[0]  # the common case: the arrays as given
            if every:
                raw = self._perturb(victim, obs, actions, rows, sims)
            else:
                raw = self._perturb(victim, obs[idx], actions[idx], rows[idx], sims)
            if type(raw) is not np.ndarray:  # (the projection makes float64 of any array)
                raw = raw.numpy() if torch.is_tensor(raw) else np.asarray(raw, dtype=np.float64)
            proj = project_lp_ball_np(raw, self._cap(rows[idx]), self.spatial_p)  # raises on NaN/inf
            if every:
                delta = proj
            else:
                delta[idx] = proj
            self._charge(rows if every else rows[idx], proj)
        if rows.size == 1:
            self.t[rows[0]] += 1
        else:
            self.t[rows] += 1
        return delta

    @abstractmethod
    def _perturb(self, victim, obs: np.ndarray, actions: np.ndarray, rows: np.ndarray, sims) -> Any:
        """Proposed δ (m, d) for the given rows."""

    @abstractmethod
    def _cap(self, rows: np.ndarray) -> np.ndarray:
        """Largest allowed ‖δ‖_{p_s} now, per row (absolute units)."""

    def _charge(self, rows: np.ndarray, delta: np.ndarray) -> None:
        pass

    def _objective(self, victim, obs, params=None):
        """(surrogate_fn, None), or (None, closed-form numpy gradient) when the victim has one and exact
        gradients are asked for. ``params``: the states' surrogate terms if already computed; otherwise the
        victim reuses those of its last ``act`` on these observations, so no state is forwarded twice."""
        if getattr(self, "grad_mode", "autograd") == "autograd":
            grad = victim.grad_fn(obs, params)
            if grad is not None:
                return None, grad
        return victim.surrogate_fn(obs, params), None

    # -- description ----------------------------------------------------------------------------------------
    def config(self) -> dict[str, Any]:
        return {"attack": self.name, "budget": self.budget, "spatial": norm_name(self.spatial_p),
                "relative": self.relative, "start_step": self.start_step, "seed": self.seed}

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.config().items() if k != "attack")
        return f"{type(self).__name__}({args})"
