"""The JSON Schema of a grid file (``eval/*.yaml``): its keys, their types and the shape of each agent entry.

Numbers may come as strings (YAML 1.1 reads ``1e3`` as one); the parser casts them and checks their ranges.
"""

from __future__ import annotations

from typing import Any

from robust_rl.attacks import GRADIENT_OPTIONS

__all__ = ["ATTACK_OPTION_KEYS", "GRID_KEYS", "GRID_SCHEMA", "STEP_BUDGET_NAMES"]

ATTACK_OPTION_KEYS = GRADIENT_OPTIONS | {"paper_code", "start_step"}
STEP_BUDGET_NAMES = ("B/H", "B/sqrt(H)", "B")


def _one_or_list(item: dict[str, Any], expect: str) -> dict[str, Any]:
    """One ``item`` or a non-empty list of them."""
    return {"if": {"type": "array"}, "then": {"items": item, "minItems": 1},
            "else": {**item, "x-expect": f"{expect} or a list of them"}}


_NAME = {"type": "string", "x-expect": "a name"}
_NUMBER = {"type": ["number", "string"], "x-expect": "a number"}
_WHOLE = {"type": ["integer", "number", "string"], "x-expect": "a whole number"}
_AGENT = {
    "if": {"type": "object"},
    "then": {"properties": {"agent": {"type": "string", "x-fix": "give the zoo name or the model's path"},
                            "algo": {"type": ["string", "null"]}, "env": {"type": "string"},
                            "name": {"type": ["string", "null"]}},
             "required": ["agent"], "additionalProperties": False},
    "else": {"type": "string", "x-expect": "a zoo name/path or a mapping {agent, algo, env, name}"},
}

GRID_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "type": "object",
    "x-expect": "a mapping of grid keys",
    "properties": {
        "name": _NAME,
        "description": {"type": "string"},
        "agents": {**_one_or_list(_AGENT, "an agent"),
                   "x-fix": "list zoo:<name> entries or {agent: path, env: EnvId}"},
        "attacks": _one_or_list(_NAME, "an attack name"),
        "spatial": _one_or_list(_NAME, "a norm (l1, l2, linf)"),
        "temporal": _one_or_list(_NAME, "a norm (l1, l2)"),
        "budgets": _one_or_list(_NUMBER, "a number"),
        "horizons": _one_or_list(_WHOLE, "a whole number"),
        "step_budget": {"enum": list(STEP_BUDGET_NAMES)},
        "episodes": _WHOLE,
        "seed": _WHOLE,
        "deterministic": {"type": "boolean"},
        "relative": {"type": "boolean"},
        "attack_options": {"type": ["object", "null"], "properties": {k: {} for k in sorted(ATTACK_OPTION_KEYS)},
                           "additionalProperties": False},
        "trace": {"if": {"type": "array"}, "then": {"items": _NAME},
                  "else": {"type": ["boolean", "null", "string"], "x-expect": "true, false, an attack name or a list"}},
        "max_steps": {"type": ["integer", "number", "string", "null"], "x-expect": "a whole number or null"},
        "n_envs": {"type": ["integer", "number", "string", "null"], "x-expect": "a whole number or null"},
        "threat": {"type": ["string", "null"], "x-expect": "a threat model's name or file"},
        "faults": {"if": {"type": "null"}, "then": {}, "else": _one_or_list(_NAME, "a fault name")},
    },
    "required": ["agents"],
    "additionalProperties": False,
}

GRID_KEYS = set(GRID_SCHEMA["properties"])
