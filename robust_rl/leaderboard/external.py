"""External evaluations: reading the file an outside attacker sends and appending it to an entry (add-evaluation)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from robust_rl.errors import UserError, short
from robust_rl.leaderboard.entry import (
    _evaluation_schema_errors,
    check_evaluation,
    load_entry,
    parse_entry_json,
    write_entry,
)

__all__ = ["MAX_EVALUATION_BYTES", "read_evaluation", "add_evaluation"]

MAX_EVALUATION_BYTES = 1 << 20  # an external evaluation's file


def read_evaluation(path: str | Path) -> dict[str, Any]:
    """One external evaluation from a JSON file (the entry files' parser: size, depth, finite numbers), checked
    against ``$defs/external_evaluation`` of the entry schema."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"no evaluation file {short(str(path))}; pass a JSON file with by, attack, date, seeds, "
                        "budgets (docs/leaderboard.md)")
    if path.stat().st_size > MAX_EVALUATION_BYTES:
        raise UserError(f"{path}: {path.stat().st_size} bytes, over the {MAX_EVALUATION_BYTES >> 20} MiB of an "
                        "evaluation file")
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError:
        raise UserError(f"{path}: not UTF-8 text; an evaluation file is JSON") from None
    data = parse_entry_json(text, str(path))
    _evaluation_schema_errors(data, str(path))
    return data


def _same(a: Mapping[str, Any], b: Mapping[str, Any]) -> bool:
    keys = ("by", "attack", "date", "budgets")
    return all(a.get(k) == b.get(k) for k in keys)


def add_evaluation(entry_path: str | Path, eval_path: str | Path) -> tuple[Path, dict[str, Any]]:
    """Append the evaluation in ``eval_path`` to the entry at ``entry_path`` (validated, then written atomically
    in place); returns ``(path, lowest_score of the updated entry)``."""
    from robust_rl.leaderboard.provenance import lowest_score

    entry_path = Path(entry_path)
    entry = load_entry(entry_path)
    ev = read_evaluation(eval_path)
    check_evaluation(entry, ev, str(eval_path))
    ev = {**ev, "budgets": sorted(({"budget": float(c["budget"]), "returns": [float(r) for r in c["returns"]]}
                                   for c in ev["budgets"]), key=lambda c: c["budget"])}
    have = list(entry.get("external_evaluations") or [])
    if any(_same(old, ev) for old in have):
        raise UserError(f"{eval_path}: this evaluation ({ev['by']}, {ev['attack']}, {ev['date']}) is already recorded "
                        f"in {entry_path}; nothing to add")
    entry["external_evaluations"] = have + [ev]
    path = write_entry(entry, entry_path.parent.parent)
    return path, lowest_score(entry)
