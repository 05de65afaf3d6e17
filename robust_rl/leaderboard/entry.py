"""Leaderboard entries: one JSON per (agent, track), validated against ``entry.schema.json`` and for consistency.

An entry lives at ``<root>/<track>/<name>.json`` (default root ``results/leaderboard``). Validation is two
steps, both raising ``ValueError`` with one line naming the file, the field and the fix:

1. the JSON Schema (``jsonschema``, draft 2020-12): required fields, types, hashes, seed lists;
2. consistency the schema cannot say: the per-seed lists match the seed lists, each budget's worst case is
   the per-seed minimum over its attacks and names a winner that reaches it, means are the means of the
   returns, budgets increase, the track starts with the env, a ranked (non-quick) entry has the protocol's
   episode counts, and ``robust_auc`` is the mean normalised worst-case return over the grid; the provenance
   fields (``robust_rl.leaderboard.provenance``) fit the entry: a claimed budget is a grid budget, and each
   external evaluation has the entry's attack seeds, grid budgets and one finite return per seed.

Reading or writing an entry adds a third: ``robust_rl.leaderboard.validate.check_entry_consistency``, which
refuses what a re-run of the protocol would not write (the threat file's attack set and grid, the protocol's
seeds, every summary, CI and flag recomputed from the per-seed returns). Entry files are parsed with limits
(size, nesting depth, integer digits, finite numbers), so a hostile file is one line, never a traceback.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from robust_rl.errors import UserError, short
from robust_rl.io import atomic_write

__all__ = ["SCHEMA_FILE", "DEFAULT_ROOT", "schema", "validate_entry", "read_entry", "load_entry", "write_entry",
           "find_entries", "ranked", "parse_entry_json", "MAX_ENTRY_BYTES", "MAX_DEPTH", "check_evaluation"]

SCHEMA_FILE = Path(__file__).with_name("entry.schema.json")
DEFAULT_ROOT = Path("results") / "leaderboard"
_TOL = 1e-9
#: Limits of an entry file: bytes (the committed ones are ~50 kB), nesting depth, digits of an integer.
MAX_ENTRY_BYTES = 8 << 20
MAX_DEPTH = 32
MAX_INT_DIGITS = 20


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
        raise UserError(f"{where}: {_cut(path)}: {_cut(error.message, 200)} (see {SCHEMA_FILE.name})")


def _cut(text: str, limit: int = 80) -> str:
    """``text`` on one line, at most ``limit`` characters (schema messages quote the submitted value)."""
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _check_summary(s: dict[str, Any], n: int, field: str, where: str) -> None:
    if len(s["returns"]) != n:
        raise UserError(f"{where}: {field}.returns has {len(s['returns'])} values for {n} seeds: one return per seed")
    ran = [r for r in s["returns"] if r is not None]  # protocol 4's cascade: null where it skipped the seed
    if not ran:
        if s["mean"] is not None or s.get("ci95") is not None:
            raise UserError(f"{where}: {field} ran on no seed but has a mean or a CI; both are null then")
        return
    if s["mean"] is None or not _close(s["mean"], float(np.mean(ran))):
        raise UserError(f"{where}: {field}.mean {short(s['mean'])} is not the mean of its returns "
                        f"({float(np.mean(ran))!r})")
    if s.get("ci95") is None:
        raise UserError(f"{where}: {field}.ci95 is null, but it has returns; give their bootstrap CI")
    low, high = s["ci95"]
    if not low <= high:
        raise UserError(f"{where}: {field}.ci95 {short(s['ci95'])} has low > high")


def validate_entry(data: Any, *, where: str = "entry") -> dict[str, Any]:
    """Check ``data`` against the schema and for consistency; return it unchanged. ValueError on the first problem."""
    _schema_errors(data, where)
    from robust_rl.leaderboard.normalise import constants

    try:
        constants(data["env"])
    except UserError:
        raise UserError(f"{where}: env {short(data['env'])} has no leaderboard track (no normalisation constants in "
                        "robust_rl/leaderboard/constants.json)") from None
    if not data["track"].startswith(f"{data['env']}__"):
        raise UserError(f"{where}: track {short(data['track'])} does not start with env {short(data['env'])}: "
                        f"a track is '<env>__<threat model>'")
    n_clean, n_attack = len(data["seeds"]["clean"]), len(data["seeds"]["attack"])
    if not data["quick"]:
        from robust_rl.leaderboard.protocol import ATTACK_EPISODES, CLEAN_EPISODES

        if n_clean < CLEAN_EPISODES or n_attack < ATTACK_EPISODES:
            raise UserError(f"{where}: a ranked entry needs >= {CLEAN_EPISODES} clean and >= {ATTACK_EPISODES} "
                             f"attack seeds, got {n_clean} and {n_attack}; rerun without --quick")
    _check_summary(data["clean"], n_clean, "clean", where)
    previous = -math.inf
    running, cells_by_budget = None, {}
    for i, cell in enumerate(data["budgets"]):
        field = f"budgets/{i}"
        if not cell["budget"] > previous:
            raise UserError(f"{where}: {field}.budget {cell['budget']!r} is not above the previous one: "
                             "list budgets in increasing order, each once")
        previous = cell["budget"]
        worst, attacks = cell["worst"], cell["attacks"]
        _check_summary(worst, n_attack, f"{field}/worst", where)
        for name, s in attacks.items():
            _check_summary(s, n_attack, f"{field}/attacks/{name}", where)
        if len(worst["winner_per_seed"]) != n_attack:
            raise UserError(f"{where}: {field}/worst.winner_per_seed has {len(worst['winner_per_seed'])} names "
                             f"for {n_attack} seeds")
        table = np.array([attacks[a]["returns"] for a in attacks], dtype=float)  # (attacks, seeds); null -> NaN
        if np.isnan(table).all(axis=0).any():
            raise UserError(f"{where}: {field}: seed {int(np.argmax(np.isnan(table).all(axis=0)))} has no attack's "
                            "return; the cascade's first attack runs on every seed")
        minima = np.nanmin(table, axis=0)
        # protocol 4 nests budgets: the worst case is the running minimum over every budget up to this one, and
        # its witness (attack, budget) is where it was reached
        nested = "witness_budget_per_seed" in worst
        if nested:
            running = minima if i == 0 or running is None else np.minimum(running, minima)
            cells_by_budget[float(cell["budget"])] = attacks
        for j, (r, winner) in enumerate(zip(worst["returns"], worst["winner_per_seed"])):
            want = float(running[j]) if nested else float(minima[j])
            if not _close(r, want):
                raise UserError(f"{where}: {field}/worst.returns[{j}] = {r!r} is not the per-seed minimum over "
                                 f"the attacks{' at every budget up to this one' if nested else ''} ({want!r})")
            at = cells_by_budget.get(float(worst["witness_budget_per_seed"][j]), {}) if nested else attacks
            if winner not in at or at[winner]["returns"][j] is None or not _close(at[winner]["returns"][j], r):
                raise UserError(f"{where}: {field}/worst.winner_per_seed[{j}] = {winner!r} is not an attack "
                                 f"reaching the worst case {r!r}")
    _check_auc(data, where)
    _check_provenance(data, where)
    return data


def _check_provenance(data: dict[str, Any], where: str) -> None:
    """``claimed`` names grid budgets; every external evaluation fits the entry (seeds, budgets, finite)."""
    grid = [float(c["budget"]) for c in data["budgets"]]
    claimed = data.get("claimed")
    if isinstance(claimed, dict):
        for row in claimed.get("worst", []):
            if float(row["budget"]) not in grid:
                raise UserError(f"{where}: claimed.worst has the budget {row['budget']!r}, not one of the grid {grid}; "
                                "claim numbers at the entry's budgets")
    for i, ev in enumerate(data.get("external_evaluations") or []):
        check_evaluation(data, ev, f"{where}: external_evaluations/{i}")


def _check_auc(data: dict[str, Any], where: str) -> None:
    from robust_rl.leaderboard.normalise import normalise

    if data["robust_auc"].get("floored"):  # protocol 4: each episode's normalised return floored at 0 first
        expected = float(np.mean([np.maximum(normalise(data["env"], b["worst"]["returns"]), 0.0).mean()
                                  for b in data["budgets"]]))
    else:
        expected = float(np.mean([normalise(data["env"], b["worst"]["mean"]) for b in data["budgets"]]))
    if not _close(data["robust_auc"]["mean"], expected):
        raise UserError(f"{where}: robust_auc.mean {data['robust_auc']['mean']!r} is not the mean normalised "
                        f"worst-case return over the grid ({expected!r})")


def _depth(data: Any, limit: int) -> int:
    """Nesting depth of ``data`` (lists and dicts), counted without recursion; stops once past ``limit``."""
    deepest, stack = 0, [(data, 1)]
    while stack:
        v, d = stack.pop()
        if isinstance(v, dict | list):
            deepest = max(deepest, d)
            if deepest > limit:
                return deepest
            stack.extend((x, d + 1) for x in (v.values() if isinstance(v, dict) else v))
    return deepest


def parse_entry_json(text: str | bytes, where: str) -> Any:
    """``json.loads`` with the limits of an entry file: at most ``MAX_ENTRY_BYTES``, nested at most
    ``MAX_DEPTH`` deep, integers of at most ``MAX_INT_DIGITS`` digits, finite numbers only (no NaN, Infinity
    or 1e999). UserError (one line) otherwise."""
    if len(text) > MAX_ENTRY_BYTES:
        raise UserError(f"{where}: {len(text)} bytes, over the {MAX_ENTRY_BYTES >> 20} MiB of an entry file")

    def parse_int(s: str) -> int:
        if len(s.lstrip("-")) > MAX_INT_DIGITS:
            raise UserError(f"{where}: an integer of {len(s.lstrip('-'))} digits ({short(s, 30)}); entry integers "
                            f"have at most {MAX_INT_DIGITS}")
        return int(s)

    def parse_float(s: str) -> float:
        v = float(s)
        if not math.isfinite(v):
            raise UserError(f"{where}: the number {short(s, 30)} is not finite as a float; entry numbers are finite")
        return v

    def parse_constant(s: str) -> float:
        raise UserError(f"{where}: {s} is not a number an entry may hold; entry numbers are finite")

    try:
        data = json.loads(text, parse_int=parse_int, parse_float=parse_float, parse_constant=parse_constant)
    except json.JSONDecodeError as e:
        raise UserError(f"{where}: not valid JSON ({e})") from None
    except RecursionError:  # the C scanner's depth guard: an array or object nested ~1000 deep
        raise UserError(f"{where}: nested too deeply to parse; an entry is nested at most {MAX_DEPTH} deep") from None
    if _depth(data, MAX_DEPTH) > MAX_DEPTH:
        raise UserError(f"{where}: nested more than {MAX_DEPTH} deep; an entry is a few levels of objects and lists")
    return data


def read_entry(path: str | Path) -> dict[str, Any]:
    """One entry file parsed with the limits of ``parse_entry_json`` and checked by ``validate_entry`` (schema and
    internal arithmetic), without the re-run checks against a threat file (``load_entry`` adds those)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no entry file {str(path)!r}; entries live at results/leaderboard/<track>/<name>.json")
    if path.stat().st_size > MAX_ENTRY_BYTES:
        raise UserError(f"{path}: {path.stat().st_size} bytes, over the {MAX_ENTRY_BYTES >> 20} MiB of an entry file")
    raw = path.read_bytes()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise UserError(f"{path}: not UTF-8 text; an entry file is JSON") from None
    data = parse_entry_json(text, str(path))
    return validate_entry(data, where=str(path))


def load_entry(path: str | Path, *, threat=None) -> dict[str, Any]:
    """Read and validate one entry file (schema, internal arithmetic, and consistency with a re-run).

    ``threat``: the ThreatModel to check it against (default: the shipped one its ``threat`` names); ``verify``
    passes the one the entry records, so an entry stays loadable for a re-run after the threat file changed."""
    from robust_rl.leaderboard.validate import check_entry_consistency

    path = Path(path)
    data = read_entry(path)
    check_entry_consistency(data, where=str(path), threat=threat)
    if path.stem != data["name"] or path.parent.name != data["track"]:
        raise UserError(f"{path}: an entry named {data['name']!r} on track {data['track']!r} belongs at "
                        f"<root>/{data['track']}/{data['name']}.json")
    return data


def write_entry(data: dict[str, Any], root: str | Path = DEFAULT_ROOT, *, threat=None) -> Path:
    """Validate ``data`` and write it atomically to ``<root>/<track>/<name>.json``; return that path.

    ``threat``: the ThreatModel the entry was run under (default: the shipped one its ``threat`` names)."""
    from robust_rl.leaderboard.validate import check_entry_consistency

    validate_entry(data)
    check_entry_consistency(data, threat=threat)
    root = Path(root)
    if root.exists() and not root.is_dir():
        raise UserError(f"entries root {short(str(root))} is a file, not a folder; pass a folder (--out DIR)")
    path = root / data["track"] / f"{data['name']}.json"
    if path.parent.exists() and not path.parent.is_dir():
        raise UserError(f"{short(str(path.parent))} is a file, not a folder; move it or pass another --out")
    return atomic_write(path, json.dumps(data, indent=1) + "\n", mkdir=True)


def find_entries(root: str | Path = DEFAULT_ROOT) -> list[tuple[Path, dict[str, Any]]]:
    """Every entry under ``root`` (validated), sorted by (track, name)."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"no leaderboard folder {str(root)!r}; submit an entry first "
                                "(robust-rl leaderboard submit ...) or pass --root")
    found = [(p, load_entry(p)) for p in sorted(root.glob("*/*.json"))]
    return sorted(found, key=lambda pe: (pe[1]["track"], pe[1]["name"]))


def _rankable(e: dict[str, Any]) -> bool:
    from robust_rl.leaderboard.protocol import PROTOCOL_VERSION

    return e["protocol_version"] == PROTOCOL_VERSION and not e["quick"] and e.get("dirty") is not True


def ranked(entries: list[dict[str, Any]]) -> list[tuple[int | None, dict[str, Any]]]:
    """One track's entries in board order: full entries of the current protocol from a committed tree ranked by
    robust AUC (ties: clean return), then, unranked, full entries of an older protocol (their numbers were
    measured by different rules: resubmit to rank them), entries computed from a tree with uncommitted
    changes (``dirty``: their commit does not reproduce them) and quick ones.

    The AUC ranked by is the lowest score (``robust_rl.leaderboard.provenance.ranking_auc``): the entry's own,
    or, when others' external evaluations are recorded, the per-seed minimum of its worst case and theirs,
    rescored. Equal robust AUC and clean return share a rank (1, 2, 2, 4, ...).
    """
    from robust_rl.leaderboard.protocol import PROTOCOL_VERSION
    from robust_rl.leaderboard.provenance import ranking_auc

    tracks = {e["track"] for e in entries}
    if len(tracks) > 1:
        raise ValueError(f"ranked() takes one track's entries, got tracks {sorted(tracks)}")
    auc = {id(e): ranking_auc(e) for e in entries if _rankable(e)}
    full = sorted((e for e in entries if _rankable(e)), key=lambda e: (-auc[id(e)], -e["clean"]["mean"], e["name"]))
    out: list[tuple[int | None, dict[str, Any]]] = []
    for i, e in enumerate(full):
        prev = out[-1] if out else None
        same = prev is not None and (auc[id(prev[1])], prev[1]["clean"]["mean"]) == (auc[id(e)], e["clean"]["mean"])
        out.append((prev[0] if same else i + 1, e))  # type: ignore[index]
    old = sorted((e for e in entries if not e["quick"] and e["protocol_version"] != PROTOCOL_VERSION),
                 key=lambda e: e["name"])
    dirty = sorted((e for e in entries if not e["quick"] and e["protocol_version"] == PROTOCOL_VERSION
                    and e.get("dirty") is True), key=lambda e: e["name"])
    quick = sorted((e for e in entries if e["quick"]), key=lambda e: e["name"])
    return out + [(None, e) for e in old + dirty + quick]


def unranked_label(entry: dict[str, Any]) -> str:
    """Why an entry has no rank: "quick (unranked)", "protocol 2 (unranked)", "quick, protocol 2" or "dirty tree
    (unranked)" (a full entry of the current protocol computed from a tree with uncommitted changes)."""
    from robust_rl.leaderboard.protocol import PROTOCOL_VERSION

    old = entry["protocol_version"] != PROTOCOL_VERSION
    if entry["quick"]:
        return f"quick, protocol {entry['protocol_version']}" if old else "quick (unranked)"
    if old:
        return f"protocol {entry['protocol_version']} (unranked)"
    return "dirty tree (unranked)"


# -- external evaluations recorded in an entry: checked with it (reading and appending one: leaderboard.external)
def _evaluation_schema_errors(data: Any, where: str) -> None:
    from jsonschema import Draft202012Validator
    from jsonschema.exceptions import best_match

    sub = {"$defs": schema()["$defs"], "$ref": "#/$defs/external_evaluation"}
    error = best_match(Draft202012Validator(sub).iter_errors(data))
    if error is not None:
        path = "/".join(str(p) for p in error.absolute_path) or "(top level)"
        raise UserError(f"{where}: {_cut(path)}: {_cut(error.message, 200)} (see $defs/external_evaluation in "
                        f"{SCHEMA_FILE.name})")


def check_evaluation(entry: Mapping[str, Any], ev: Mapping[str, Any], where: str = "evaluation") -> None:
    """An external evaluation fits ``entry``: the entry's attack seeds in order, budgets of the entry's grid
    (each once), one finite return per seed. UserError (one line) naming the value and the fix."""
    import datetime

    _evaluation_schema_errors(ev, where)
    try:
        datetime.date.fromisoformat(ev["date"])
    except ValueError:
        raise UserError(f"{where}: date {short(ev['date'])} is not a calendar date; give YYYY-MM-DD") from None
    if not ev.get("commit") and not ev.get("url"):
        raise UserError(f"{where}: gives neither commit nor url; say where the attack's code is (url: https://..., "
                        "commit: its git hash)")
    seeds = list(entry["seeds"]["attack"])
    if list(ev["seeds"]) != seeds:
        raise UserError(f"{where}: seeds {short(list(ev['seeds']), 60)} are not the entry's attack seeds "
                        f"{short(seeds, 60)}; attack the same episodes, in the entry's order")
    grid = [float(c["budget"]) for c in entry["budgets"]]
    seen: set[float] = set()
    for i, cell in enumerate(ev["budgets"]):
        b = float(cell["budget"])
        if b not in grid:
            raise UserError(f"{where}: budgets[{i}].budget {b:g} is not a budget of the entry's grid {grid}; "
                            "evaluate at the entry's budgets")
        if b in seen:
            raise UserError(f"{where}: budget {b:g} is listed twice; give each budget once")
        seen.add(b)
        returns = cell["returns"]
        if len(returns) != len(seeds):
            raise UserError(f"{where}: budgets[{i}] (B={b:g}) has {len(returns)} returns for {len(seeds)} seeds; "
                            "give one worst-case return per attack seed")
        for j, r in enumerate(returns):
            if isinstance(r, bool) or not isinstance(r, int | float) or not math.isfinite(float(r)):
                raise UserError(f"{where}: budgets[{i}].returns[{j}] (B={b:g}) is {short(r)}, not a finite number; "
                                "every return is finite")
