"""What a grid's parsers share: the ``Grid`` and ``AgentSpec`` records, ``GridError`` and the list-key reader."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from robust_rl.errors import UserError, short

#: Grid keys that a threat model sets (a grid with ``threat:`` must not give them itself).
THREAT_SETS = ("spatial", "temporal", "horizons", "relative", "step_budget")


class GridError(UserError):
    """A grid file is malformed; the message names the key and the fix."""


@dataclass(frozen=True)
class AgentSpec:
    agent: str
    env_id: str
    algo: str | None = None
    name: str | None = None

    @property
    def label(self) -> str:
        return self.name or (self.agent[4:] if self.agent.startswith("zoo:") else Path(self.agent).stem)


@dataclass
class Grid:
    name: str
    agents: list[AgentSpec]
    attacks: list[str]
    spatial: list[str] = field(default_factory=lambda: ["l2"])
    temporal: list[str] = field(default_factory=lambda: ["l2"])
    budgets: list[float] = field(default_factory=lambda: [4.0])
    horizons: list[int] = field(default_factory=lambda: [5])
    step_budget: str = "B/H"
    episodes: int = 10
    seed: int = 0
    deterministic: bool = True
    relative: bool = False
    attack_options: dict[str, Any] = field(default_factory=dict)
    trace: list[str] = field(default_factory=list)
    max_steps: int | None = None
    n_envs: int | None = None
    description: str = ""
    threat: str | None = None
    env_budgets: dict[str, list[float]] = field(default_factory=dict)  # per-env grids from the threat model
    kind: str | None = None  # a threat of another kind (pr-mdp, nr-mdp, faults, coupled)
    kind_grids: dict[str, dict[str, list[float]]] = field(default_factory=dict)  # env -> fault ("" if none) -> grid
    threat_specs: dict[str, dict[str, Any]] = field(default_factory=dict)  # env -> KindThreat.env_spec

    def budgets_for(self, env_id: str) -> list[float]:
        return list(self.env_budgets.get(env_id, self.budgets))

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def as_list(value, key, cast, check=None):
    """``value`` (one item or a list) as a non-empty list, each item ``cast`` and ``check(v, key)``ed; a
    GridError naming ``key`` otherwise."""
    items = value if isinstance(value, list) else [value]
    out = []
    for item in items:
        try:
            v = cast(item)
        except (TypeError, ValueError):
            raise GridError(f"grid key {key!r}: bad value {short(item)}") from None
        if check is not None:
            try:
                check(v, key)
            except GridError:
                raise
            except UserError as exc:
                raise GridError(f"grid key {key!r}: {exc}") from None
        out.append(v)
    if not out:
        raise GridError(f"grid key {key!r} is empty; give at least one value")
    return out
