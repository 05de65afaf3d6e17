"""Leaderboard entries: one JSON per (agent, track), validated against ``entry.schema.json`` and for consistency.

An entry lives at ``<root>/<track>/<name>.json`` (default root ``results/leaderboard``). Validation is two
steps, both raising ``ValueError`` with one line naming the file, the field and the fix:

1. the JSON Schema (``jsonschema``, draft 2020-12): required fields, types, hashes, seed lists;
2. consistency the schema cannot say: the per-seed lists match the seed lists, each budget's worst case is
   the per-seed minimum over its attacks and names a winner that reaches it, means are the means of the
   returns, budgets increase, the track starts with the env, a ranked (non-quick) entry has the protocol's
   episode counts, and ``robust_auc`` is the mean normalised worst-case return over the grid.
"""

from __future__ import annotations

import json
import math
import os
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["SCHEMA_FILE", "DEFAULT_ROOT", "schema", "validate_entry", "load_entry", "write_entry", "find_entries",
           "ranked"]

SCHEMA_FILE = Path(__file__).with_name("entry.schema.json")
DEFAULT_ROOT = Path("results") / "leaderboard"
_TOL = 1e-9


@cache
def schema() -> dict[str, Any]:
    return json.loads(SCHEMA_FILE.read_text())


def _close(a: float, b: float) -> bool:
    return math.isclose(a, b, rel_tol=_TOL, abs_tol=_TOL)


def _schema_errors(data: Any, where: str) -> None:
    from jsonschema import Draft202012Validator
    from jsonschema.exceptions import best_match

    error = best_match(Draft202012Validator(schema()).iter_errors(data))
    if error is not None:
        path = "/".join(str(p) for p in error.absolute_path) or "(top level)"
        raise ValueError(f"{where}: {path}: {error.message} (see {SCHEMA_FILE.name})")


def _check_summary(s: dict[str, Any], n: int, field: str, where: str) -> None:
    if len(s["returns"]) != n:
        raise ValueError(f"{where}: {field}.returns has {len(s['returns'])} values for {n} seeds: one return per seed")
    if not _close(s["mean"], float(np.mean(s["returns"]))):
        raise ValueError(f"{where}: {field}.mean {s['mean']!r} is not the mean of its returns "
                         f"({float(np.mean(s['returns']))!r})")
    low, high = s["ci95"]
    if not low <= high:
        raise ValueError(f"{where}: {field}.ci95 {s['ci95']!r} has low > high")


def validate_entry(data: Any, *, where: str = "entry") -> dict[str, Any]:
    """Check ``data`` against the schema and for consistency; return it unchanged. ValueError on the first problem."""
    _schema_errors(data, where)
    if not data["track"].startswith(f"{data['env']}__"):
        raise ValueError(f"{where}: track {data['track']!r} does not start with env {data['env']!r}: "
                         f"a track is '<env>__<threat model>'")
    n_clean, n_attack = len(data["seeds"]["clean"]), len(data["seeds"]["attack"])
    if not data["quick"]:
        from robust_rl.leaderboard.protocol import ATTACK_EPISODES, CLEAN_EPISODES

        if n_clean < CLEAN_EPISODES or n_attack < ATTACK_EPISODES:
            raise ValueError(f"{where}: a ranked entry needs >= {CLEAN_EPISODES} clean and >= {ATTACK_EPISODES} "
                             f"attack seeds, got {n_clean} and {n_attack}; rerun without --quick")
    _check_summary(data["clean"], n_clean, "clean", where)
    previous = -math.inf
    for i, cell in enumerate(data["budgets"]):
        field = f"budgets/{i}"
        if not cell["budget"] > previous:
            raise ValueError(f"{where}: {field}.budget {cell['budget']!r} is not above the previous one: "
                             "list budgets in increasing order, each once")
        previous = cell["budget"]
        worst, attacks = cell["worst"], cell["attacks"]
        _check_summary(worst, n_attack, f"{field}/worst", where)
        for name, s in attacks.items():
            _check_summary(s, n_attack, f"{field}/attacks/{name}", where)
        if len(worst["winner_per_seed"]) != n_attack:
            raise ValueError(f"{where}: {field}/worst.winner_per_seed has {len(worst['winner_per_seed'])} names "
                             f"for {n_attack} seeds")
        table = np.array([attacks[a]["returns"] for a in attacks], dtype=float)  # (attacks, seeds)
        minima = table.min(axis=0)
        for j, (r, winner) in enumerate(zip(worst["returns"], worst["winner_per_seed"])):
            if not _close(r, float(minima[j])):
                raise ValueError(f"{where}: {field}/worst.returns[{j}] = {r!r} is not the per-seed minimum over "
                                 f"the attacks ({float(minima[j])!r})")
            if winner not in attacks or not _close(attacks[winner]["returns"][j], r):
                raise ValueError(f"{where}: {field}/worst.winner_per_seed[{j}] = {winner!r} is not an attack "
                                 f"reaching the worst case {r!r}")
    _check_auc(data, where)
    return data


def _check_auc(data: dict[str, Any], where: str) -> None:
    from robust_rl.leaderboard.normalise import normalise

    expected = float(np.mean([normalise(data["env"], b["worst"]["mean"]) for b in data["budgets"]]))
    if not _close(data["robust_auc"]["mean"], expected):
        raise ValueError(f"{where}: robust_auc.mean {data['robust_auc']['mean']!r} is not the mean normalised "
                         f"worst-case return over the grid ({expected!r})")


def load_entry(path: str | Path) -> dict[str, Any]:
    """Read and validate one entry file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no entry file {str(path)!r}; entries live at results/leaderboard/<track>/<name>.json")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not valid JSON ({e})") from None
    validate_entry(data, where=str(path))
    if path.stem != data["name"] or path.parent.name != data["track"]:
        raise ValueError(f"{path}: an entry named {data['name']!r} on track {data['track']!r} belongs at "
                         f"<root>/{data['track']}/{data['name']}.json")
    return data


def write_entry(data: dict[str, Any], root: str | Path = DEFAULT_ROOT) -> Path:
    """Validate ``data`` and write it atomically to ``<root>/<track>/<name>.json``; return that path."""
    validate_entry(data)
    path = Path(root) / data["track"] / f"{data['name']}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    os.replace(tmp, path)
    return path


def find_entries(root: str | Path = DEFAULT_ROOT) -> list[tuple[Path, dict[str, Any]]]:
    """Every entry under ``root`` (validated), sorted by (track, name)."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"no leaderboard folder {str(root)!r}; submit an entry first "
                                "(robust-rl leaderboard submit ...) or pass --root")
    found = [(p, load_entry(p)) for p in sorted(root.glob("*/*.json"))]
    return sorted(found, key=lambda pe: (pe[1]["track"], pe[1]["name"]))


def ranked(entries: list[dict[str, Any]]) -> list[tuple[int | None, dict[str, Any]]]:
    """One track's entries in board order: full entries of the current protocol ranked by robust AUC (ties:
    clean return), then, unranked, full entries of an older protocol (their numbers were measured by different
    rules: resubmit to rank them) and quick ones.

    Equal robust AUC and clean return share a rank (1, 2, 2, 4, ...).
    """
    from robust_rl.leaderboard.protocol import PROTOCOL_VERSION

    tracks = {e["track"] for e in entries}
    if len(tracks) > 1:
        raise ValueError(f"ranked() takes one track's entries, got tracks {sorted(tracks)}")
    current = [e for e in entries if e["protocol_version"] == PROTOCOL_VERSION]
    full = sorted((e for e in current if not e["quick"]),
                  key=lambda e: (-e["robust_auc"]["mean"], -e["clean"]["mean"], e["name"]))
    out: list[tuple[int | None, dict[str, Any]]] = []
    for i, e in enumerate(full):
        prev = out[-1] if out else None
        same = prev is not None and (prev[1]["robust_auc"]["mean"], prev[1]["clean"]["mean"]) == (
            e["robust_auc"]["mean"], e["clean"]["mean"])
        out.append((prev[0] if same else i + 1, e))  # type: ignore[index]
    old = sorted((e for e in entries if not e["quick"] and e["protocol_version"] != PROTOCOL_VERSION),
                 key=lambda e: e["name"])
    quick = sorted((e for e in entries if e["quick"]), key=lambda e: e["name"])
    return out + [(None, e) for e in old + quick]


def unranked_label(entry: dict[str, Any]) -> str:
    """Why an entry has no rank: "quick (unranked)", "protocol 2 (unranked)" or "quick, protocol 2"."""
    from robust_rl.leaderboard.protocol import PROTOCOL_VERSION

    old = entry["protocol_version"] != PROTOCOL_VERSION
    if entry["quick"]:
        return f"quick, protocol {entry['protocol_version']}" if old else "quick (unranked)"
    return f"protocol {entry['protocol_version']} (unranked)"
