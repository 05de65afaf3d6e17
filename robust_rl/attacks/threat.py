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
Validation names the unknown key or the bad value (ValueError, one line).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from robust_rl.attacks.base import check_budget
from robust_rl.attacks.budget import step_budget
from robust_rl.attacks.kinds import parse_kind_threat
from robust_rl.attacks.order import ATTACK_ORDER
from robust_rl.attacks.projections import norm_name, norm_order
from robust_rl.attacks.registry import REGISTRY
from robust_rl.errors import UserError
from robust_rl.specs import find_spec, shipped_names, spec_folder

THREAT_KEYS = {"name", "description", "spatial", "temporal", "horizon", "relative", "step_budget", "budgets",
               "suite"}
STEP_BUDGETS = ("window", "B/H")
SUITE_ATTACKS = ATTACK_ORDER[1:]  # every attack but the nominal run, in the order they are listed
#: Constructor arguments a suite never sets: the threat model and the evaluation own them.
_OWNED = {"self", "budget", "horizon", "spatial_p", "temporal_p", "relative", "seed", "pattern", "adversary", "fit",
          "env_id", "universal", "per_step"}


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


def _allowed_options(attack: str) -> set[str] | None:
    """Constructor keywords of the attack class (plus fit/training settings); None if it is not built."""
    spec = REGISTRY["plan" if attack == "plan_universal" else attack]
    try:
        keywords = spec.keywords()
    except (ImportError, AttributeError):
        return None
    return keywords - _OWNED | spec.fit_options


def _where(source: str) -> str:
    return f" in {source}" if source else ""


def parse_threat(raw: Any, *, default_name: str = "threat", source: str = "") -> ThreatModel:
    """Validate a threat-model mapping; errors name the key or value and the fix."""
    w = _where(source)
    if isinstance(raw, dict) and "kind" in raw:  # PR-MDP, NR-MDP, faults, coupled: robust_rl.attacks.kinds
        return parse_kind_threat(raw, default_name=default_name, source=source)
    if not isinstance(raw, dict):
        raise UserError(f"threat model{w} must be a mapping with keys {', '.join(sorted(THREAT_KEYS))}")
    unknown = sorted(set(raw) - THREAT_KEYS)
    if unknown:
        raise UserError(f"threat model{w}: unknown key(s) {unknown}; allowed: {', '.join(sorted(THREAT_KEYS))}")
    try:
        spatial = norm_name(raw.get("spatial", "l2"))
    except UserError:
        raise UserError(f"threat model{w}: spatial: bad value {raw.get('spatial')!r}; use l1, l2 or linf") from None
    try:
        temporal = norm_name(raw.get("temporal", "l2"))
    except UserError:
        temporal = None
    if temporal not in ("l1", "l2"):
        raise UserError(f"threat model{w}: temporal: bad value {raw.get('temporal')!r}; use l1 or l2")
    horizon = raw.get("horizon", 5)
    if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
        raise UserError(f"threat model{w}: horizon: bad value {horizon!r}; use an integer >= 1")
    relative = raw.get("relative", False)
    if not isinstance(relative, bool):
        raise UserError(f"threat model{w}: relative: bad value {relative!r}; use true or false")
    step_budget = str(raw.get("step_budget", "window"))
    if step_budget not in STEP_BUDGETS:
        raise UserError(f"threat model{w}: step_budget: bad value {step_budget!r}; use window or B/H")
    budgets = _budgets(raw.get("budgets") or {}, w)
    suite = _suite(raw.get("suite") or {}, w)
    return ThreatModel(name=str(raw.get("name", default_name)), spatial=spatial, temporal=temporal,
                       horizon=int(horizon), relative=relative, budgets=budgets, suite=suite,
                       step_budget=step_budget, description=str(raw.get("description", "")), source=source)


def _budgets(raw: Any, w: str) -> dict[str, tuple[float, ...]]:
    if not isinstance(raw, dict):
        raise UserError(f"threat model{w}: budgets: expected a mapping env id -> list of budgets, got {raw!r}")
    from robust_rl.envs import check_env_id

    out = {}
    for env_id, grid in raw.items():
        try:
            check_env_id(str(env_id))
        except UserError as exc:
            raise UserError(f"threat model{w}: budgets: {str(exc).splitlines()[0]}") from None
        items = grid if isinstance(grid, list) else [grid]
        if not items:
            raise UserError(f"threat model{w}: budgets.{env_id} is empty; give at least one budget")
        values = []
        for item in items:
            if isinstance(item, bool):
                raise UserError(f"threat model{w}: budgets.{env_id}: bad value {item!r}; use numbers >= 0")
            try:
                values.append(check_budget(item, f"budgets.{env_id}"))
            except UserError as exc:
                raise UserError(f"threat model{w}: {exc}") from None
        if sorted(values) != values or len(set(values)) != len(values):
            raise UserError(f"threat model{w}: budgets.{env_id} must increase strictly, got {values}")
        out[str(env_id)] = tuple(values)
    return out


def _suite(raw: Any, w: str) -> dict[str, dict[str, Any]]:
    if isinstance(raw, list):
        raw = {str(name): {} for name in raw}
    if not isinstance(raw, dict):
        raise UserError(f"threat model{w}: suite: expected a mapping attack -> options, got {raw!r}")
    out = {}
    for attack, opts in raw.items():
        key = str(attack).lower()
        if key not in SUITE_ATTACKS:
            raise UserError(f"threat model{w}: suite: unknown attack {attack!r}; use {', '.join(SUITE_ATTACKS)}")
        opts = {} if opts is None else opts
        if not isinstance(opts, dict):
            raise UserError(f"threat model{w}: suite.{key}: expected a mapping of options, got {opts!r}")
        allowed = _allowed_options(key)
        if allowed is None:
            raise UserError(f"threat model{w}: suite.{key}: the {key!r} attack is not available in this "
                             f"checkout; remove it from the suite")
        bad = sorted(set(opts) - allowed)
        if bad:
            raise UserError(f"threat model{w}: suite.{key}: unknown option(s) {bad}; allowed: "
                             f"{', '.join(sorted(allowed))}")
        out[key] = dict(opts)
    return out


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

