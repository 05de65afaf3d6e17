"""The one rule that turns a window budget B into the per-step cap b of an attack that caps each step."""

from __future__ import annotations

from robust_rl.attacks.projections import norm_order


def step_budget(budget: float, horizon: int, temporal_p: float | int | str = 1) -> float:
    """b = B / H^{1/p_t}: the largest constant per-step norm whose ℓ_{p_t} norm over a window of H steps is B.

    ``temporal_p`` is the temporal norm of the rule (1, 2, inf, or a name ``l1``/``l2``/``linf``), an explicit
    argument because callers hold to different rules on purpose: p_t = 1 gives the paper's B / H, p_t = 2 gives
    B / √H, p_t = inf gives B itself (every step of the window at the full budget). ``budget`` and ``horizon`` are
    used as given (callers check them); the result is computed as ``budget / horizon ** (1 / p_t)``."""
    return budget / horizon ** (1.0 / norm_order(temporal_p))
