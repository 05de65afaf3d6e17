"""Threat models as YAML (the top-level ``attacks/`` folder): norms, window, budget grids, attack suite.

A threat-model file::

    name: action-l2l2-h5          # defaults to the file's stem
    description: ...
    spatial: l2                   # norm across action dimensions: l1 | l2 | linf
    temporal: l2                  # norm across the steps of a window: l1 | l2
    horizon: 5                    # window length H
    relative: false               # budgets in env action units (false) or fractions of the box diameter
    step_budget: window           # per-step cap b of random/MAS: window (B / H^(1/p_t), fits every window) | B/H
    budgets:                      # the window budget grid B of every env this threat model covers
      Hopper-v5: [0.1, 0.25, 0.5, 1.0]
    suite:                        # the attacks of a worst case, with their options
      random: {}
      mas: {steps: 25}
      las: {steps: 25}
      universal: {period: 1, population: 24}
      plan: {candidates: 32}
      learned: {}

Every attack of a worst case is held to the same windowed threat model: per window of H steps (from the
episode start), the ℓ_{p_t} norm of the per-step ℓ_{p_s} norms of δ is at most B. Random and MAS have a
per-step cap only; with ``step_budget: window`` it is b = B / H^{1/p_t} (B/H for ℓ1, B/√H for ℓ2), the
largest constant per-step norm that fits every window. ``B/H`` is the paper's choice (smaller for ℓ2).

``load_threat("action-l2l2-h5")`` resolves a bare name to ``attacks/<name>.yaml`` (the working directory's, else
the shipped one: ``robust_rl.specs.find_spec``); a path is read as is.
Validation (``robust_rl.attacks.threat_schema``, then what a schema cannot say) names the file, the unknown key or
the bad value and the fix (``UserError``, one line).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from robust_rl.attacks.base import check_budget
from robust_rl.attacks.budget import step_budget
from robust_rl.attacks.kinds import parse_kind_threat
from robust_rl.attacks.projections import norm_order
from robust_rl.attacks.threat_schema import (
    ADDITIVE_KEYS,
    STEP_BUDGETS,
    SUITE_ATTACKS,
    _allowed_options,
    additive_schema,
    canonical,
    suite_options,
)
from robust_rl.errors import UserError
from robust_rl.spec_schema import problem
from robust_rl.specs import find_spec, shipped_names, spec_folder

__all__ = ["STEP_BUDGETS", "SUITE_ATTACKS", "THREAT_KEYS", "ThreatModel", "default_folder", "load_threat",
           "parse_threat"]

#: The keys of an additive threat file (``robust_rl.attacks.threat_schema``).
THREAT_KEYS = ADDITIVE_KEYS


def default_folder() -> Path:
    """The shipped ``attacks/`` folder: package data in a wheel, the top-level folder in a checkout."""
    return spec_folder("attacks")


@dataclass(frozen=True)
class ThreatModel:
    """A windowed action-space threat model and the budget grid and attack suite evaluated under it."""

    name: str
    spatial: str = "l2"
    temporal: str = "l2"
    horizon: int = 5
    relative: bool = False
    budgets: dict[str, tuple[float, ...]] = field(default_factory=dict)
    suite: dict[str, dict[str, Any]] = field(default_factory=dict)
    step_budget: str = "window"
    description: str = ""
    source: str = ""

    def budgets_for(self, env_id: str) -> tuple[float, ...]:
        if env_id not in self.budgets:
            where = f" ({self.source})" if self.source else ""
            known = ", ".join(sorted(self.budgets)) or "none"
            raise UserError(f"threat model {self.name!r}{where} has no budget grid for {env_id!r}; "
                             f"add 'budgets: {{{env_id}: [...]}}' (it has: {known})")
        return self.budgets[env_id]

    @property
    def step_temporal(self) -> float:
        """The temporal norm p_t of the per-step rule b = B / H^{1/p_t} (``budget.step_budget``): the threat's
        own temporal norm under ``step_budget: window``, 1 (b = B / H) under ``B/H``."""
        return 1.0 if self.step_budget == "B/H" else norm_order(self.temporal)

    def step_cap(self, budget: float) -> float:
        """Per-step cap b of the per-step attacks (random, MAS) for window budget B."""
        return step_budget(check_budget(budget), self.horizon, self.step_temporal)

    def options(self, attack: str) -> dict[str, Any]:
        return dict(self.suite.get(attack, {}))

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "description": self.description, "spatial": self.spatial,
                "temporal": self.temporal, "horizon": self.horizon, "relative": self.relative,
                "step_budget": self.step_budget, "budgets": {k: list(v) for k, v in self.budgets.items()},
                "suite": {k: dict(v) for k, v in self.suite.items()}}


def _where(source: str) -> str:
    return f" in {source}" if source else ""


def parse_threat(raw: Any, *, default_name: str = "threat", source: str = "") -> ThreatModel:
    """Validate a threat-model mapping (``threat_schema``, then what a schema cannot say); errors name the key or
    value and the fix."""
    w = _where(source)
    if isinstance(raw, dict) and "kind" in raw:  # PR-MDP, NR-MDP, faults, coupled: robust_rl.attacks.kinds
        return parse_kind_threat(raw, default_name=default_name, source=source)
    raw = canonical(raw)  # the spellings the loader has always read (L2, MAS), as the schema spells them
    bad = problem(raw, additive_schema(), label="key")
    if bad is not None:
        raise UserError(f"threat model{w}: {bad}")
    budgets = _budgets(raw.get("budgets") or {}, w)
    suite = _suite(suite_options(raw.get("suite")), w)
    return ThreatModel(name=str(raw.get("name", default_name)), spatial=raw.get("spatial", "l2"),
                       temporal=raw.get("temporal", "l2"), horizon=int(raw.get("horizon", 5)),
                       relative=raw.get("relative", False), budgets=budgets, suite=suite,
                       step_budget=str(raw.get("step_budget", "window")), description=str(raw.get("description", "")),
                       source=source)


def _budgets(raw: dict[str, Any], w: str) -> dict[str, tuple[float, ...]]:
    """The checked grids: env ids gymnasium knows, budgets cast (YAML 1.1 reads 1e-3 as text) and finite, each
    grid strictly increasing."""
    from robust_rl.envs import check_env_id

    out = {}
    for env_id, grid in raw.items():
        try:
            check_env_id(str(env_id))
        except UserError as exc:
            raise UserError(f"threat model{w}: budgets: {str(exc).splitlines()[0]}") from None
        values = []
        for item in grid if isinstance(grid, list) else [grid]:
            try:
                values.append(check_budget(item, f"budgets.{env_id}"))
            except UserError as exc:
                raise UserError(f"threat model{w}: {exc}") from None
        if sorted(values) != values or len(set(values)) != len(values):
            raise UserError(f"threat model{w}: budgets.{env_id} must increase strictly, got {values}")
        out[str(env_id)] = tuple(values)
    return out


def _suite(suite: dict[str, dict[str, Any]], w: str) -> dict[str, dict[str, Any]]:
    """The checked suite; an attack this installation cannot build (the schema left its options open) is refused."""
    for key in suite:
        if _allowed_options(key) is None:
            raise UserError(f"threat model{w}: suite.{key}: the {key!r} attack is not available in this "
                             f"checkout; remove it from the suite")
    return suite


def load_threat(path_or_name: str | Path) -> ThreatModel:
    """A ThreatModel from a YAML path, or from ``attacks/<name>.yaml`` for a bare name."""
    text = str(path_or_name)
    path = find_spec("attacks", text)  # a path, a bare name, or "attacks/<file>" from any working directory
    if not path.is_file():
        known = ", ".join(shipped_names("attacks")) or "none"
        raise FileNotFoundError(f"threat model {text!r} not found; give a YAML path or one of: {known}")
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise UserError(f"threat model {str(path)!r} is not valid YAML: {str(exc).splitlines()[0]}") from None
    source = f"attacks/{path.name}" if path.parent.resolve() == default_folder() else str(path)
    return parse_threat(raw, default_name=path.stem, source=source)

