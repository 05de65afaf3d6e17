"""The JSON Schema of a threat file (``attacks/*.yaml``): its keys, their types and ranges, per kind.

Two families of files (``robust_rl.attacks.threat`` reads the first, ``robust_rl.attacks.kinds`` the second):

- the additive windowed ℓp threat (no ``kind:`` key): ``ADDITIVE_KEYS``; norms from ``robust_rl.attacks.projections``
  (spatial ``NORMS``, temporal ``TEMPORAL_NORMS``), ``step_budget`` one of ``STEP_BUDGETS``, a budget grid per
  env, a suite of ``SUITE_ATTACKS`` whose options are each attack class's constructor keywords (the registry's);
- a threat of another kind (``kind:`` one of ``KINDS``): ``COMMON_KEYS`` and the kind's ``EXTRA_KEYS``, a grid
  per env in the kind's range (``value_range``; faults: one grid per fault of ``FAULTS``), a suite of the attacks
  that apply to the kind (``SUITES``, ``WHY_NOT``).

``threat_schema()`` is the whole file (either family), ``additive_schema()`` and ``KIND_SCHEMA`` each family; the
loaders check a file with ``robust_rl.spec_schema.problem`` first. The schema describes the canonical spelling;
the loaders have always read a few others and still do, by spelling them canonically before the check: a norm as
``norm_name`` reads it (``L2``, ``2``, ``inf``), a suite's attack names in any case. What no schema can say stays
in the loaders: env ids (gymnasium's registry), budget strings (YAML 1.1 reads ``1e-3`` as text; cast by
``check_budget``), strictly increasing grids, a ``step_bound`` for every env of a coupled grid, and an attack
whose module this installation lacks.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Any

from robust_rl.attacks.coupled import INITIAL
from robust_rl.attacks.faults import FAULTS
from robust_rl.attacks.order import ATTACK_ORDER
from robust_rl.attacks.projections import _ORDERS, norm_name, norm_order
from robust_rl.attacks.registry import GRADIENT_OPTIONS, REGISTRY
from robust_rl.errors import UserError

__all__ = ["ADDITIVE_KEYS", "COMMON_KEYS", "COUPLED_NORMS", "EXTRA_KEYS", "KINDS", "KIND_SCHEMA", "NORMS",
           "STEP_BUDGETS", "SUITES", "SUITE_ATTACKS", "TEMPORAL_NORMS", "WHY_NOT", "additive_schema", "canonical",
           "suite_options", "threat_schema", "value_range"]

_DRAFT = "https://json-schema.org/draft/2020-12/schema"

# -- the names ------------------------------------------------------------------------------------------------------
#: Spatial norms (across action dimensions): every norm the projections implement.
NORMS = tuple(norm_name(p) for p in _ORDERS)
#: Temporal norms (across the steps of a window): the finite ones (LAS projects onto ℓ1 or ℓ2 windows).
TEMPORAL_NORMS = tuple(n for n in NORMS if math.isfinite(norm_order(n)))
#: Spatial norms of a coupled threat: CoupledAttack has no ℓ1 coupling.
COUPLED_NORMS = tuple(n for n in NORMS if norm_order(n) != 1.0)
#: ``step_budget`` of an additive threat: b = B / H^{1/p_t} (``window``) or the paper's b = B / H.
STEP_BUDGETS = ("window", "B/H")
#: The attacks of an additive suite: every attack but the nominal run, in the order they are listed.
SUITE_ATTACKS = ATTACK_ORDER[1:]
#: Constructor arguments a suite never sets: the threat model and the evaluation own them.
_OWNED = {"self", "budget", "horizon", "spatial_p", "temporal_p", "relative", "seed", "pattern", "adversary", "fit",
          "env_id", "universal", "per_step"}

KINDS = ("pr-mdp", "nr-mdp", "faults", "coupled")
COMMON_KEYS = {"name", "kind", "description", "budgets", "suite"}
EXTRA_KEYS = {"pr-mdp": set(), "nr-mdp": set(), "faults": {"onsets", "noop"},
              "coupled": {"spatial", "step_bound", "initial", "relative"}}
_FIT = {"candidates", "fit_episodes", "fit_seed", "fit_max_steps"}
#: Per kind: the suite's attacks and the options each may set.
SUITES: dict[str, dict[str, set[str]]] = {
    "pr-mdp": {"random": set(), "universal": set(_FIT), "learned": {"units"}, "plan": {"tail"}},
    "nr-mdp": {"random": set(), "universal": set(_FIT), "learned": {"units"}, "plan": {"tail"}},
    "faults": {"random": {"onsets"}, "universal": _FIT | {"onsets"}, "learned": set()},
    "coupled": {"random": set(), "mas": set(GRADIENT_OPTIONS),
                "universal": {"population", "iterations", "elite_frac", "fit_episodes", "fit_max_steps", "fit_seed"},
                "learned": set(), "plan": {"candidates", "iterations", "tail", "replan_every", "warm_mean"}},
}
WHY_NOT = {"pr-mdp": "the adversary chooses ā, it does not step a δ along a surrogate gradient",
           "nr-mdp": "the adversary chooses ā, it does not step a δ along a surrogate gradient",
           "faults": "a fault is a choice of actuators and onset, not a δ to optimise (its learned trigger times it)",
           "coupled": "its look-ahead plans windows, not a coupled δ sequence (plan does plan one)"}


def value_range(kind: str, fault: str | None = None) -> dict[str, Any]:
    """The range of one grid value of ``kind`` (faults: of ``fault``): ``{lo, hi, integer}`` (hi None: no cap)."""
    if kind in ("pr-mdp", "nr-mdp"):
        return {"lo": 0.0, "hi": 1.0, "integer": False}
    if kind == "coupled":
        return {"lo": 0.0, "hi": None, "integer": False}
    if kind != "faults":
        raise UserError(f"kind: bad value {kind!r}; use {', '.join(KINDS)}")
    if fault not in FAULTS:
        raise UserError(f"unknown fault {fault!r}; use {', '.join(FAULTS)}")
    return {"lo": 0.0, "hi": 1.0, "integer": False} if fault == "gain" else {"lo": 1.0, "hi": None, "integer": True}


def _allowed_options(attack: str) -> set[str] | None:
    """Constructor keywords of the attack class (plus fit/training settings); None if it is not built."""
    spec = REGISTRY["plan" if attack == "plan_universal" else attack]
    try:
        keywords = spec.keywords()
    except (ImportError, AttributeError):
        return None
    return keywords - _OWNED | spec.fit_options


# -- the spellings the loaders read ---------------------------------------------------------------------------------
def _norm_spelling(value: Any) -> Any:
    """A norm as ``norm_name`` reads it (``L2``, ``2``, ``inf``) by its canonical name; anything else unchanged, for
    the schema to refuse."""
    try:
        return norm_name(value)
    except UserError:
        return value


def canonical(raw: Any) -> Any:
    """``raw`` (a threat file's mapping) as the schema spells it: the suite's attack names in lower case, and for
    an additive threat (no ``kind:``) its norms by name. A copy; anything but a mapping comes back as is."""
    if not isinstance(raw, dict):
        return raw
    out = dict(raw)
    suite = out.get("suite")
    if isinstance(suite, list):
        out["suite"] = [name.lower() if isinstance(name, str) else name for name in suite]
    elif isinstance(suite, dict):
        out["suite"] = {(k.lower() if isinstance(k, str) else k): v for k, v in suite.items()}
    if "kind" not in out:
        out.update({k: _norm_spelling(out[k]) for k in ("spatial", "temporal") if k in out})
    return out


def suite_options(suite: Any) -> dict[str, dict[str, Any]]:
    """A checked suite as a mapping attack -> options (a list gives each attack none; null options are none)."""
    if isinstance(suite, list):
        return {str(name): {} for name in suite}
    return {str(k): dict(v or {}) for k, v in (suite or {}).items()}


# -- the pieces -----------------------------------------------------------------------------------------------------
_NAME = {"type": ["string", "number"], "x-expect": "a name"}
_DESCRIPTION = {"type": ["string", "null"]}


def _one_or_list(item: dict[str, Any], expect: str) -> dict[str, Any]:
    """One ``item`` or a non-empty list of them (the loaders read one value as a grid of one)."""
    return {"if": {"type": "array"}, "then": {"items": item, "minItems": 1},
            "else": {**item, "x-expect": f"{expect} or a list of them"}}


def _number(lo: float | None = None, hi: float | None = None, *, integer: bool = False) -> dict[str, Any]:
    """A number (a whole one with ``integer``) in [lo, hi]."""
    out: dict[str, Any] = {"type": "integer" if integer else "number"}
    if lo is not None:
        out["minimum"] = int(lo) if integer else lo
    if hi is not None:
        out["maximum"] = hi
    span = f"in [{lo:g}, {'inf' if hi is None else f'{hi:g}'}]" if lo is not None else ""
    out["x-expect"] = f"{'a whole number' if integer else 'a number'} {span}".strip()
    return out


def _grid(kind: str, fault: str | None = None) -> dict[str, Any]:
    """One env's grid of ``kind`` (faults: of ``fault``): a value of its range or a non-empty list of them."""
    rng = value_range(kind, fault)
    item = _number(rng["lo"], rng["hi"], integer=rng["integer"])
    return _one_or_list(item, item["x-expect"])


def _per_env(value: dict[str, Any], expect: str, fix: str | None = None) -> dict[str, Any]:
    """A mapping env id -> ``value`` (env ids are checked against gymnasium's registry by the loaders)."""
    out = {"type": "object", "x-expect": expect, "additionalProperties": value}
    return {**out, "x-fix": fix} if fix else out


def _options(allowed: set[str] | None, unknown: str | None = None) -> dict[str, Any]:
    """A suite entry: a mapping of ``allowed`` options or null (``allowed`` None: any, the loader decides)."""
    out: dict[str, Any] = {"type": ["object", "null"], "x-expect": "a mapping of options (or nothing: {})"}
    if allowed is None:
        return out
    out.update(properties={k: {} for k in sorted(allowed)}, additionalProperties=False)
    return {**out, "x-unknown": unknown} if unknown else out


def _suite(entries: dict[str, dict[str, Any]], unknown: str, *, required: bool) -> dict[str, Any]:
    """A suite: a mapping attack -> options, or a list of attack names (each with no options)."""
    mapping: dict[str, Any] = {"type": ["object"] if required else ["object", "null"],
                               "x-expect": "a mapping attack -> options or a list of attack names",
                               "properties": entries, "additionalProperties": False, "x-unknown": unknown}
    names: dict[str, Any] = {"items": {"enum": list(entries)}}
    out = {"if": {"type": "array"}, "then": names, "else": mapping}
    if required:
        mapping["minProperties"] = 1
        names["minItems"] = 1
        out["x-fix"] = f"list its attacks, e.g. suite: {{{next(iter(entries))}: {{}}}}"
    return out


# -- the additive threat ------------------------------------------------------------------------------------------
_BUDGET = {"type": ["number", "string"], "minimum": 0, "x-expect": "a budget (a number >= 0)"}

ADDITIVE_KEYS = {"name", "description", "spatial", "temporal", "horizon", "relative", "step_budget", "budgets",
                 "suite"}


@lru_cache(maxsize=1)
def additive_schema() -> dict[str, Any]:
    """The additive windowed threat (no ``kind:``). Built on first use: a suite's options are its attack classes'
    constructor keywords, which imports them (an attack this installation lacks takes any options here)."""
    entries = {a: _options(_allowed_options(a)) for a in SUITE_ATTACKS}
    schema = {
        "$schema": _DRAFT,
        "type": "object",
        "x-expect": "a mapping of threat keys",
        "properties": {
            "name": _NAME,
            "description": _DESCRIPTION,
            "spatial": {"enum": list(NORMS)},
            "temporal": {"enum": list(TEMPORAL_NORMS)},
            "horizon": {"type": "integer", "minimum": 1, "x-expect": "a whole number >= 1"},
            "relative": {"type": "boolean"},
            "step_budget": {"enum": list(STEP_BUDGETS)},
            "budgets": {"type": ["object", "null"], "x-expect": "a mapping env id -> list of budgets",
                        "additionalProperties": _one_or_list(_BUDGET, "a budget (a number >= 0)")},
            "suite": _suite(entries, f"the suite's attacks are {', '.join(SUITE_ATTACKS)}", required=False),
        },
        "additionalProperties": False,
        "x-unknown": f"allowed: {', '.join(sorted(ADDITIVE_KEYS))} (a threat of another kind names it: kind: "
                     f"{' | '.join(KINDS)})",
    }
    assert set(schema["properties"]) == ADDITIVE_KEYS
    return schema


# -- the other kinds ------------------------------------------------------------------------------------------------
def _kind_suite(kind: str) -> dict[str, Any]:
    takes = SUITES[kind]
    entries = {a: _options(opts, f"{a} under {kind} takes "
                                 f"{', '.join(sorted(opts)) if opts else 'no options'}") for a, opts in takes.items()}
    return _suite(entries, f"a {kind} suite takes {', '.join(takes)}; anything else does not apply to {kind} "
                           f"({WHY_NOT[kind]})", required=True)


def _kind_budgets(kind: str) -> dict[str, Any]:
    fix = "give a grid per env, e.g. budgets: {Hopper-v5: [...]}"
    if kind != "faults":
        return {**_per_env(_grid(kind), "a mapping env id -> grid", fix), "minProperties": 1}
    per_fault = {"type": "object", "x-expect": f"a mapping fault ({', '.join(FAULTS)}) -> grid", "minProperties": 1,
                 "properties": {f: _grid(kind, f) for f in FAULTS}, "additionalProperties": False,
                 "x-unknown": f"the faults are {', '.join(FAULTS)}"}
    return {**_per_env(per_fault, "a mapping env id -> {fault: grid}", fix), "minProperties": 1}


_EXTRA: dict[str, dict[str, Any]] = {
    "onsets": _one_or_list(_number(0, None, integer=True), "an onset step (a whole number >= 0)"),
    "noop": _per_env({"type": ["array", "null"], "items": {"type": "number"},
                      "x-expect": "the no-op command (a list of numbers) or null"}, "a mapping env id -> no-op"),
    "spatial": {"enum": list(COUPLED_NORMS)},
    "initial": {"enum": list(INITIAL)},
    "relative": {"type": "boolean"},
    "step_bound": _per_env(_one_or_list(_number(0, None), "a per-step cap b (a number >= 0)"),
                           "a mapping env id -> b", "give b per env, e.g. step_bound: {Hopper-v5: 0.1}"),
}
assert set().union(*EXTRA_KEYS.values()) == set(_EXTRA)


def _kind_file(kind: str) -> dict[str, Any]:
    """A file of ``kind``: its keys, no others."""
    keys = COMMON_KEYS | EXTRA_KEYS[kind]
    props = {"name": _NAME, "kind": {}, "description": _DESCRIPTION, "budgets": _kind_budgets(kind),
             "suite": _kind_suite(kind), **{k: _EXTRA[k] for k in sorted(EXTRA_KEYS[kind])}}
    assert set(props) == keys
    required = ["budgets", "suite", *(["step_bound"] if kind == "coupled" else [])]
    return {"type": "object", "x-expect": "a mapping of threat keys", "properties": props, "required": required,
            "additionalProperties": False, "x-unknown": f"allowed for kind {kind}: {', '.join(sorted(keys))}"}


#: A threat file of another kind: ``kind`` picks the keys.
KIND_SCHEMA: dict[str, Any] = {
    "$schema": _DRAFT,
    "type": "object",
    "x-expect": "a mapping of threat keys",
    "properties": {"kind": {"enum": list(KINDS), "x-fix": f"give kind: {' | '.join(KINDS)}"}},
    "required": ["kind"],
    "allOf": [{"if": {"properties": {"kind": {"const": k}}, "required": ["kind"]}, "then": _kind_file(k)}
              for k in KINDS],
}


@lru_cache(maxsize=1)
def threat_schema() -> dict[str, Any]:
    """A threat file of either family: with a ``kind:`` key ``KIND_SCHEMA``, else ``additive_schema()``."""
    kinds = {k: v for k, v in KIND_SCHEMA.items() if k != "$schema"}
    additive = {k: v for k, v in additive_schema().items() if k != "$schema"}
    return {"$schema": _DRAFT, "if": {"type": "object", "required": ["kind"]}, "then": kinds, "else": additive}
