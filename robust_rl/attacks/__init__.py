"""Action-space attacks: projections (pure functions), Random, MAS and LAS, and the registry that builds them."""

from __future__ import annotations

from robust_rl.attacks.base import Attack, apply
from robust_rl.attacks.budget import step_budget
from robust_rl.attacks.las import LAS
from robust_rl.attacks.mas import MAS
from robust_rl.attacks.projections import project_lp_ball, project_mixed_ball
from robust_rl.attacks.random_attack import RandomAttack
from robust_rl.attacks.registry import ATTACK_NAMES, GRADIENT_OPTIONS, REGISTRY, is_windowed, make_attack

__all__ = ["ATTACK_NAMES", "GRADIENT_OPTIONS", "LAS", "MAS", "REGISTRY", "Attack", "RandomAttack", "apply",
           "is_windowed", "make_attack", "project_lp_ball", "project_mixed_ball", "step_budget"]
