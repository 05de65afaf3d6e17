"""The order in which attacks are listed: in tables, figures, reports and a threat's suite."""

from __future__ import annotations

__all__ = ["ATTACK_ORDER", "attack_rank"]

#: The nominal run first, then the attacks from the simplest to those that are fitted or trained.
ATTACK_ORDER = ("none", "random", "mas", "las", "universal", "plan", "learned")


def attack_rank(name: object) -> int:
    """``name``'s place in ``ATTACK_ORDER``; anything else comes after every listed attack."""
    try:
        return ATTACK_ORDER.index(name)  # type: ignore[arg-type]
    except ValueError:
        return len(ATTACK_ORDER)
