"""Threat files of the other kinds (``kind:`` pr-mdp, nr-mdp, faults, coupled): parse them, build their attacks.

A file of ``attacks/`` with a ``kind:`` key is read by ``parse_kind_threat`` (``robust_rl.attacks.threat``
reads the additive windowed ones). Keys, besides ``name``, ``description``, ``budgets`` and ``suite``:

- ``pr-mdp`` / ``nr-mdp``: ``budgets`` = the α grid per env (in [0, 1], increasing);
- ``faults``: ``budgets`` = per env, a grid per fault (``stuck``/``drop``: numbers of faulty actuators,
  ``delay``: k, ``gain``: the lost gain 1 − g; see ``robust_rl.attacks.faults``); ``onsets``: the onset grid of
  the universal fault search; optional ``noop`` per env;
- ``coupled``: ``budgets`` = the ε grid per env; ``step_bound``: b per env; ``spatial``: l2 | linf;
  ``initial``: free | zero; ``relative``: bool.

The attack factory for these files, which runs the fits (the universal ā and fault searches, the coupled
universal δ), is ``robust_rl.eval.kind_search.build_kind_attack``: fitting evaluates the victim, which is eval's
floor. ``SUITES`` and ``WHY_NOT`` say which attacks apply to each kind; they, ``KINDS`` and ``value_range`` live
with the file's JSON Schema in ``robust_rl.attacks.threat_schema`` (which the parser checks first) and are
re-exported here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from robust_rl.attacks.threat_schema import KIND_SCHEMA, KINDS, SUITES, WHY_NOT, canonical, suite_options, value_range
from robust_rl.errors import UserError
from robust_rl.spec_schema import problem

__all__ = ["KINDS", "PARAMETER", "SUITES", "WHY_NOT", "KindThreat", "check_grid", "parse_kind_threat",
           "value_range"]


@dataclass(frozen=True)
class KindThreat:
    """A threat file of another kind: its grids and suite (module doc)."""

    name: str
    kind: str
    budgets: dict[str, Any] = field(default_factory=dict)
    suite: dict[str, dict[str, Any]] = field(default_factory=dict)
    params: dict[str, Any] = field(default_factory=dict)
    description: str = ""
    source: str = ""

    def budgets_for(self, env_id: str, fault: str | None = None) -> tuple:
        """The grid for ``env_id`` (faults: for ``fault``)."""
        if env_id not in self.budgets:
            raise UserError(f"threat {self.name!r} has no budget grid for {env_id!r}; it has "
                            f"{', '.join(sorted(self.budgets)) or 'none'}")
        grid = self.budgets[env_id]
        if self.kind != "faults":
            return grid
        if fault not in grid:
            raise UserError(f"threat {self.name!r} has no {fault!r} grid for {env_id}; it has {', '.join(grid)}")
        return grid[fault]

    def to_dict(self) -> dict[str, Any]:
        grids = {e: ({f: list(g) for f, g in v.items()} if isinstance(v, dict) else list(v))
                 for e, v in self.budgets.items()}
        return {"name": self.name, "kind": self.kind, "description": self.description, "budgets": grids,
                "suite": {k: dict(v) for k, v in self.suite.items()},
                **{k: (list(v) if isinstance(v, tuple) else v) for k, v in self.params.items()}}

    def env_spec(self, env_id: str, budgets: Any = None) -> dict[str, Any]:
        """``to_dict()`` cut down to ``env_id`` (its grid, or ``budgets`` in its place; its per-env parameters):
        a plain mapping that ``parse_kind_threat`` reads back into the same threat on that env. Sweep cells
        carry it, so a cell is rebuilt from its own configuration. With ``budgets``, the takeover kinds (no
        per-env parameters) serve envs the file has no grid for."""
        if env_id not in self.budgets and (budgets is None or self.kind not in ("pr-mdp", "nr-mdp")):
            self.budgets_for(env_id)  # the one-line error that names the envs it has
        out = self.to_dict()
        out["budgets"] = {env_id: out["budgets"][env_id] if budgets is None else budgets}
        for key, value in list(out.items()):
            if key not in ("budgets", "suite") and isinstance(value, dict):
                out[key] = {e: v for e, v in value.items() if e == env_id}
        return out

    def param(self, key: str, env_id: str | None = None, default: Any = None) -> Any:
        value = self.params.get(key, default)
        if isinstance(value, dict) and env_id is not None:
            if env_id not in value:
                raise UserError(f"threat {self.name!r}: {key} has no value for {env_id!r}")
            return value[env_id]
        return value


#: What a kind's grid value is, for messages.
PARAMETER = {"pr-mdp": "α", "nr-mdp": "α", "faults": "severity", "coupled": "ε"}


def check_grid(kind: str, items: Any, where: str, fault: str | None = None) -> tuple:
    """A strictly increasing grid of ``kind``'s values (α in [0, 1]; ε >= 0; a fault's severity), else a
    one-line ``UserError`` that starts with ``where`` and names the bad value and the range."""
    return _numbers(items, where, **value_range(kind, fault))


def _numbers(items: Any, where: str, *, lo: float, hi: float | None, integer: bool = False) -> tuple:
    items = items if isinstance(items, list) else [items]
    if not items:
        raise UserError(f"{where} is empty; give at least one value")
    out = []
    for x in items:
        if isinstance(x, bool) or not isinstance(x, (int, float)) or x < lo or (hi is not None and x > hi) \
                or (integer and int(x) != x):
            kind = "integers" if integer else "numbers"
            raise UserError(f"{where}: bad value {x!r}; use {kind} in [{lo:g}, {'inf' if hi is None else f'{hi:g}'}]")
        out.append(int(x) if integer else float(x))
    if sorted(set(out)) != out:
        raise UserError(f"{where} must increase strictly, got {out}")
    return tuple(out)


def _env(env_id: Any, where: str) -> str:
    from robust_rl.envs import check_env_id

    try:
        return check_env_id(str(env_id))
    except UserError as exc:
        raise UserError(f"{where}: {str(exc).splitlines()[0]}") from None


def _budgets(kind: str, raw: dict[str, Any], w: str) -> dict[str, Any]:
    """The checked grids (``KIND_SCHEMA`` checked their shape and range): env ids gymnasium knows, values cast,
    each grid strictly increasing."""
    out: dict[str, Any] = {}
    for env_id, grid in raw.items():
        where = f"threat{w}: budgets.{env_id}"
        env = _env(env_id, where)
        if kind != "faults":
            out[env] = check_grid(kind, grid, where)
        else:
            out[env] = {f: check_grid(kind, g, f"{where}.{f}", f) for f, g in grid.items()}
    return out


def parse_kind_threat(raw: Any, *, default_name: str = "threat", source: str = "") -> KindThreat:
    """Validate a threat mapping with a ``kind:`` key (module doc): ``KIND_SCHEMA``, then what a schema cannot say
    (env ids, increasing grids, a step_bound per env of a coupled grid); errors name the key or value and the fix."""
    w = f" in {source}" if source else ""
    raw = canonical(raw)  # a suite's attack names in any case, as the schema spells them
    bad = problem(raw, KIND_SCHEMA, label="key")
    if bad is not None:
        raise UserError(f"threat{w}: {bad}")
    kind = raw["kind"]
    budgets = _budgets(kind, raw["budgets"], w)
    params: dict[str, Any] = {}
    if kind == "faults":
        params["onsets"] = _numbers(raw.get("onsets", [0]), f"threat{w}: onsets", lo=0, hi=None, integer=True)
        if "noop" in raw:
            params["noop"] = {_env(e, f"threat{w}: noop"): v for e, v in raw["noop"].items()}
    if kind == "coupled":
        bounds = raw["step_bound"]
        step_bound = {_env(e, f"threat{w}: step_bound"): _numbers(b, f"threat{w}: step_bound.{e}", lo=0.0,
                                                                  hi=None)[0] for e, b in bounds.items()}
        missing = sorted(set(budgets) - set(step_bound))
        if missing:
            raise UserError(f"threat{w}: step_bound has no b for {', '.join(missing)}; give one per env of budgets")
        params.update(spatial=str(raw.get("spatial", "l2")), initial=raw.get("initial", "free"),
                      relative=raw.get("relative", False), step_bound=step_bound)
    return KindThreat(name=str(raw.get("name", default_name)), kind=kind, budgets=budgets,
                      suite=suite_options(raw["suite"]), params=params,
                      description=str(raw.get("description", "")), source=source)
