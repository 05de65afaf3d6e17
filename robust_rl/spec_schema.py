"""A spec file's data checked against a JSON Schema (draft 2020-12), its first problem as one readable line.

The schemas are plain dicts. Besides the standard keywords, a subschema may carry

- ``x-expect``: what a value there should be, for type errors ("a number or a list of numbers");
- ``x-fix``: what to do when that key is missing ("list zoo:<name> entries");
- ``x-unknown``: what to say after an unknown key of that mapping (default: the allowed keys).

``problem`` returns the line (or None): an unknown key with its nearest known spelling and the known keys, a
missing key, a value of the wrong type or outside an enumeration, each naming the key's path
(``agents[0].env``). Range checks with a fix that depends on the value stay in the parsers.
"""

from __future__ import annotations

import difflib
from pathlib import Path
from typing import Any

from robust_rl.errors import short

__all__ = ["COUNT", "FLAG", "NUMBER", "key_path", "problem", "shown"]

#: Subschemas the spec schemas share: a whole number and a number (each with YAML's hint: it reads 1e6 as text),
#: a flag (true, false or null).
COUNT = {"type": ["integer", "number"], "x-expect": "a whole number (YAML reads 1e6 as text: write 1.0e6)"}
NUMBER = {"type": ["integer", "number"], "x-expect": "a number (YAML reads 1e-3 as text: write 1.0e-3)"}
FLAG = {"type": ["boolean", "null"]}

_TYPES = {"string": "a string", "number": "a number", "integer": "a whole number", "boolean": "true or false",
          "object": "a mapping", "array": "a list", "null": "null"}


def shown(path: str | Path) -> str:
    """A spec file's path as a message shows it: relative to the working directory when below it."""
    try:
        return Path(path).resolve().relative_to(Path.cwd().resolve()).as_posix()
    except ValueError:
        return str(path)


def key_path(path) -> str:
    """``["agents", 0, "env"]`` as ``agents[0].env``."""
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def problem(data: Any, schema: dict[str, Any], *, label: str = "key") -> str | None:
    """The first problem of ``data`` under ``schema`` as one line, or None when it conforms.

    ``label`` names a key in the message (``"grid key"`` gives ``grid key 'episodes': ...``)."""
    from jsonschema import Draft202012Validator
    from jsonschema.exceptions import best_match

    errors = list(Draft202012Validator(schema).iter_errors(data))
    error = best_match(errors)
    if error is None:
        return None
    for other in errors:  # an unknown key is likelier the cause (a typo) than the missing one beside it
        if other.validator == "additionalProperties" and other.absolute_path == error.absolute_path:
            error = other
    path = list(error.absolute_path)
    where = f"{label} {key_path(path)!r}" if path else ""
    kind, sub, value = error.validator, error.schema, error.instance
    if kind == "additionalProperties" and isinstance(value, dict):
        known = sorted(sub.get("properties", {}))
        unknown = sorted(str(k) for k in value if k not in sub.get("properties", {}))
        key = unknown[0]
        near = difflib.get_close_matches(key, known, n=1)
        hint = f" (did you mean {near[0]!r}?)" if near else ""
        name = key_path([*path, key])
        tail = sub.get("x-unknown") or f"allowed: {', '.join(known)}"
        return f"unknown {label} {name!r}{hint}; {tail}"
    if kind == "required":
        key = next(k for k in error.validator_value if not isinstance(value, dict) or k not in value)
        fix = sub.get("properties", {}).get(key, {}).get("x-fix")
        return f"{label} {key_path([*path, key])!r} is missing" + (f"; {fix}" if fix else "")
    if kind == "enum":
        return f"{where or 'value'}: {short(value)}; use one of {', '.join(map(str, error.validator_value))}"
    if kind == "minItems" and not value:
        return f"{where or 'value'} is empty; give at least one value"
    if kind == "type":
        expect = sub.get("x-expect")
        if expect is None:
            types = error.validator_value if isinstance(error.validator_value, list) else [error.validator_value]
            expect = " or ".join(_TYPES.get(t, t) for t in types)
        return f"{where}: expected {expect}, got {short(value)}" if where else f"expected {expect}, got {short(value)}"
    return f"{where or 'the data'}: {error.message.splitlines()[0][:200]}"
