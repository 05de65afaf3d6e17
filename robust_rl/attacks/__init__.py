"""Action-space attacks: projections (pure functions), Random, MAS and LAS."""

from __future__ import annotations

from robust_rl.attacks.base import Attack, apply
from robust_rl.attacks.las import LAS
from robust_rl.attacks.mas import MAS
from robust_rl.attacks.projections import project_lp_ball, project_mixed_ball
from robust_rl.attacks.random_attack import RandomAttack
from robust_rl.errors import UserError

ATTACK_NAMES = ("none", "random", "mas", "las", "universal", "learned", "plan")
GRADIENT_OPTIONS = frozenset({"steps", "step_size", "tol", "random_start", "init_radius", "grad_mode", "fd_eps",
                              "project_each_step"})

__all__ = ["ATTACK_NAMES", "LAS", "MAS", "Attack", "RandomAttack", "apply", "make_attack", "project_lp_ball",
           "project_mixed_ball"]


def make_attack(name: str, *, budget: float | None = None, horizon: int | None = None, spatial="l2",
                temporal="l2", **kwargs) -> Attack | None:
    """Build an attack by name. For ``random``/``mas``, ``budget`` is the per-step b — unless ``horizon`` is
    given, in which case b = budget / horizon (the paper's equal-budget comparison with LAS(B, H)).
    For ``las``, ``budget`` is the window budget B and ``horizon`` H (default 5)."""
    key = str(name).lower()
    if key not in ATTACK_NAMES:
        raise UserError(f"unknown attack {name!r}; use one of {', '.join(ATTACK_NAMES)}")
    if key == "none":
        return None
    if budget is None:
        raise UserError(f"attack {key!r} needs a budget (e.g. --budget 4)")
    if key == "plan":  # budget = window budget B, horizon = H, as for LAS; a shooting + CEM planner
        from robust_rl.attacks.plan import PlanAttack

        kwargs.pop("paper_code", None)
        return PlanAttack(budget=budget, horizon=5 if horizon is None else horizon, spatial_p=spatial,
                          temporal_p=temporal, **kwargs)
    if key == "universal":  # budget = window budget B, horizon = H, as for LAS
        from robust_rl.attacks.universal import UniversalAttack

        if kwargs.get("pattern") is None:
            raise UserError("attack 'universal' needs a pattern; fit one with "
                             "robust_rl.eval.universal_fit.fit_universal (the CLI fits it for --attack universal)")
        kwargs = {k: v for k, v in kwargs.items() if k not in GRADIENT_OPTIONS and k != "paper_code"}
        return UniversalAttack(budget=budget, horizon=5 if horizon is None else horizon, spatial_p=spatial,
                               temporal_p=temporal, **kwargs)
    if key == "learned":  # budget = window budget B, horizon = H, as for LAS; a trained adversary
        from robust_rl.attacks.learned import LearnedAttack

        if kwargs.get("adversary") is None:
            raise UserError("attack 'learned' needs an adversary: pass --adversary DIR (a folder or zip written "
                             "by `robust-rl adversary train`)")
        kwargs = {k: v for k, v in kwargs.items() if k not in GRADIENT_OPTIONS and k != "paper_code"}
        return LearnedAttack(budget=budget, horizon=5 if horizon is None else horizon, spatial_p=spatial,
                             temporal_p=temporal, **kwargs)
    if key == "las":
        kwargs.pop("paper_code", None)  # a random-baseline option; LAS has no paper-code variant
        return LAS(budget=budget, horizon=5 if horizon is None else horizon, spatial_p=spatial,
                   temporal_p=temporal, **kwargs)
    if horizon is not None:
        if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
            raise UserError(f"horizon must be an integer >= 1, got {horizon!r}")
        from robust_rl.attacks.base import check_budget

        budget = check_budget(budget) / horizon
    if key == "random":  # gradient options mean nothing to the random baseline
        kwargs = {k: v for k, v in kwargs.items() if k not in GRADIENT_OPTIONS}
        return RandomAttack(budget=budget, spatial_p=spatial, **kwargs)
    kwargs.pop("paper_code", None)
    return MAS(budget=budget, spatial_p=spatial, **kwargs)
