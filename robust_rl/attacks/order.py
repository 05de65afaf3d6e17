"""The order in which attacks are listed: in tables, figures, reports and a threat's suite."""

from __future__ import annotations

__all__ = ["ATTACK_ORDER", "attack_rank"]

#: The nominal run first, then the attacks from the simplest to those that are fitted or trained (plan_universal:
#: plan with the universal pattern as its tail, next to plan).
ATTACK_ORDER = ("none", "random", "mas", "las", "universal", "plan", "plan_universal", "learned")


def attack_rank(name: object) -> int:
    """``name``'s place in ``ATTACK_ORDER``; anything else comes after every listed attack."""
    try:
        return ATTACK_ORDER.index(name)  # type: ignore[arg-type]
    except ValueError:
        return len(ATTACK_ORDER)
