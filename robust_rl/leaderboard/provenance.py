"""Provenance of a leaderboard entry, as RobustBench keeps it: how the agent was trained, what its submitter
claims, and who else attacked it.

An entry may hold three provenance fields besides the measured numbers (all optional, so older entries stay
valid):

- ``training``: the recipe (a name, and the file's sha256 when it is a file here), the training seeds, the
  shipped seed and how it was chosen (free text ``how`` and an optional ``rule`` such as "median of 3 by clean
  return"). ``submit`` reads it from a provenance file (``--provenance FILE``, YAML or JSON, read with
  ``robust_rl.safe_yaml.safe_yaml_load``: plain YAML only, nothing is constructed from tags) or, for a
  zoo agent (the model's sha256 is the one its card lists), from the zoo card (``training_from_zoo``);
- ``claimed``: the submitter's own numbers (robust AUC, clean return, the worst-case mean per budget, where they
  come from), shown on the site beside the measured ones and never used to rank;
- ``external_evaluations``: a list of attacks someone else ran on the entry's own attack seeds
  (``{by, attack, date, seeds, budgets: [{budget, returns}], commit, url}``), appended by
  ``robust-rl leaderboard add-evaluation ENTRY.json EVAL.json`` (``robust_rl.leaderboard.external.add_evaluation``),
  which checks the seeds, the budgets and that every number is finite.

The board ranks an entry by its *lowest* score (``lowest_score``): each seed's worst case is the minimum of the
entry's own worst case and every external evaluation at that budget, rescored by the protocol's own scorer
(``robust_rl.leaderboard.protocol.score_budgets``: under protocol 4 nested over budgets and floored at 0).

``check_clean_tree`` refuses a ranked submission from a working tree with uncommitted changes (its ``commit``
would not reproduce it); ``recorded_threat`` rebuilds the threat model an entry records, so ``verify`` re-runs
the grid and suite the entry was made with even after the threat file changed.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from robust_rl.errors import UserError, short

__all__ = ["read_provenance", "training_from_zoo", "normalise_training", "normalise_claimed",
           "lowest_score", "ranking_auc", "check_clean_tree",
           "recorded_threat", "recorded_names", "PROVENANCE_KEYS"]

#: The keys a provenance file may hold.
PROVENANCE_KEYS = ("training", "claimed")
_TRAINING_KEYS = {"recipe", "seeds", "shipped_seed", "selection", "rule", "init_from", "timesteps", "notes"}
_CLAIMED_KEYS = {"robust_auc", "clean", "worst", "source"}
_TEXT = 2000  # longest free text kept (a card's notes, a selection)
_SHA_RE = re.compile(r"^[0-9a-f]{64}$")
#: Limits of a provenance or evaluation file (a few kB in practice).
MAX_FILE_BYTES = 1 << 20


def _number(v: Any, field: str, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(float(v)):
        raise UserError(f"{where}: {field} is {short(v)}, not a finite number; give a plain number")
    return float(v)


def _text(v: Any, field: str, where: str, *, limit: int = _TEXT, empty: bool = False) -> str:
    if not isinstance(v, str) or (not empty and not v.strip()):
        raise UserError(f"{where}: {field} is {short(v)}, not a non-empty string; quote it as text")
    if len(v) > limit:
        raise UserError(f"{where}: {field} has {len(v)} characters, more than {limit}; shorten it")
    return v


def _seed_list(v: Any, field: str, where: str) -> list[int]:
    if not isinstance(v, list) or not v or len(v) > 1000 or not all(
            isinstance(s, int) and not isinstance(s, bool) and 0 <= s < 2 ** 63 for s in v):
        raise UserError(f"{where}: {field} is {short(v)}; give a list of 1 to 1000 non-negative integer seeds")
    return [int(s) for s in v]


def _portable(name: str) -> str:
    """A path as recorded in an entry: relative to the working directory when below it, else the file name."""
    p = Path(name)
    if not p.is_absolute():
        return p.as_posix()
    try:
        return p.resolve().relative_to(Path.cwd().resolve()).as_posix()
    except ValueError:
        return p.name


def _recipe(raw: Any, where: str, base: Path | None) -> dict[str, Any]:
    """``{"name", "file", "sha256"}`` from a recipe string (a file here is hashed) or such a mapping."""
    from robust_rl.io import sha256_file

    if isinstance(raw, str):
        raw = {"name": raw}
    if not isinstance(raw, Mapping) or set(raw) - {"name", "file", "sha256"} or "name" not in raw:
        raise UserError(f"{where}: training.recipe is {short(raw)}; give a recipe file or name "
                        "(recipe: train/ppo.yaml) or {name, file, sha256}")
    name = _text(raw["name"], "training.recipe.name", where, limit=200)
    file = raw.get("file", name)
    claimed_sha = raw.get("sha256")
    if claimed_sha is not None and not (isinstance(claimed_sha, str) and _SHA_RE.match(claimed_sha)):
        raise UserError(f"{where}: training.recipe.sha256 {short(claimed_sha)} is not 64 lowercase hex digits")
    path = None
    if isinstance(file, str) and file:
        for candidate in ((base / file) if base is not None else None, Path(file)):
            if candidate is not None and candidate.is_file():
                path = candidate
                break
    if path is None:  # an inline name (or a file that is not here): recorded as given
        return {"name": name, "file": None if claimed_sha is None else _portable(str(file)), "sha256": claimed_sha}
    sha = sha256_file(path)
    if claimed_sha is not None and claimed_sha != sha:
        raise UserError(f"{where}: training.recipe.sha256 {claimed_sha[:12]}... is not the sha256 of "
                        f"{short(str(file))} here ({sha[:12]}...); fix the hash or the file")
    return {"name": name, "file": _portable(str(file)), "sha256": sha}


def normalise_training(raw: Any, where: str, *, base: Path | None = None) -> dict[str, Any]:
    """The entry's ``training`` block from a provenance file's ``training`` mapping (UserError, one line)."""
    if not isinstance(raw, Mapping):
        raise UserError(f"{where}: training is {short(raw)}, not a mapping; give recipe, seeds, shipped_seed, "
                        "selection")
    unknown = sorted(set(map(str, raw)) - _TRAINING_KEYS)
    if unknown:
        raise UserError(f"{where}: training: unknown key(s) {unknown}; allowed: {', '.join(sorted(_TRAINING_KEYS))}")
    if "recipe" not in raw:
        raise UserError(f"{where}: training has no recipe; name the recipe file (recipe: train/ppo.yaml) or the "
                        "recipe itself")
    out: dict[str, Any] = {"recipe": _recipe(raw["recipe"], where, base), "source": "provenance file"}
    out["seeds"] = _seed_list(raw["seeds"], "training.seeds", where) if raw.get("seeds") is not None else None
    shipped = raw.get("shipped_seed")
    if shipped is not None:
        shipped = _seed_list([shipped], "training.shipped_seed", where)[0]
        if out["seeds"] is not None and shipped not in out["seeds"]:
            raise UserError(f"{where}: training.shipped_seed {shipped} is not one of training.seeds {out['seeds']}; "
                            "list every seed that was trained")
    out["shipped_seed"] = shipped
    how = raw.get("selection")
    if how is None and out["seeds"] is not None and len(out["seeds"]) > 1:
        raise UserError(f"{where}: training lists {len(out['seeds'])} seeds but no selection; say how the shipped "
                        "seed was chosen (selection: \"median of 3 by clean return\")")
    out["selection"] = None if how is None else {
        "how": _text(how, "training.selection", where),
        "rule": None if raw.get("rule") is None else _text(raw["rule"], "training.rule", where, limit=200)}
    out["init_from"] = None if raw.get("init_from") is None else _text(raw["init_from"], "training.init_from", where,
                                                                       limit=200)
    ts = raw.get("timesteps")
    if ts is not None and (isinstance(ts, bool) or not isinstance(ts, int) or ts < 0):
        raise UserError(f"{where}: training.timesteps is {short(ts)}; give a non-negative integer")
    out["timesteps"] = ts
    out["notes"] = None if raw.get("notes") is None else _text(raw["notes"], "training.notes", where, empty=True)
    return out


def normalise_claimed(raw: Any, where: str) -> dict[str, Any]:
    """The entry's ``claimed`` block: ``robust_auc``, ``clean``, ``worst`` (budget -> mean worst-case return),
    ``source``; each optional, at least one number."""
    if not isinstance(raw, Mapping):
        raise UserError(f"{where}: claimed is {short(raw)}, not a mapping; give robust_auc, clean, worst, source")
    unknown = sorted(set(map(str, raw)) - _CLAIMED_KEYS)
    if unknown:
        raise UserError(f"{where}: claimed: unknown key(s) {unknown}; allowed: {', '.join(sorted(_CLAIMED_KEYS))}")
    out: dict[str, Any] = {}
    for key in ("robust_auc", "clean"):
        if raw.get(key) is not None:
            out[key] = _number(raw[key], f"claimed.{key}", where)
    worst = raw.get("worst")
    if worst is not None:
        if not isinstance(worst, Mapping) or not worst:
            raise UserError(f"{where}: claimed.worst is {short(worst)}; give budget: mean worst-case return pairs")
        rows = []
        for b, v in worst.items():
            try:
                budget = float(b)
            except (TypeError, ValueError):
                raise UserError(f"{where}: claimed.worst has the budget {short(b)}, not a number") from None
            if not (math.isfinite(budget) and budget > 0):
                raise UserError(f"{where}: claimed.worst has the budget {short(b)}; budgets are finite and > 0")
            rows.append({"budget": budget, "mean": _number(v, f"claimed.worst[{b}]", where)})
        out["worst"] = sorted(rows, key=lambda r: r["budget"])
    if not out:
        raise UserError(f"{where}: claimed holds no number; give robust_auc, clean or worst (or leave it out)")
    if raw.get("source") is not None:
        out["source"] = _text(raw["source"], "claimed.source", where, limit=500)
    return out


def read_provenance(path: str | Path) -> dict[str, Any]:
    """``{"training": ..., "claimed": ...}`` (each None when absent) from a provenance file, YAML or JSON.

    Read with the project's safe YAML loader (size and nesting caps, no Python tags), so a hostile file is one
    UserError. A recipe named in ``training`` is looked up beside the file, then in the working directory."""
    from robust_rl.safe_yaml import YamlLimits, safe_yaml_load

    path = Path(path)
    if not path.is_file():
        raise UserError(f"no provenance file {short(str(path))}; pass a YAML or JSON file with training: and "
                        "claimed: (docs/leaderboard.md)")
    raw = safe_yaml_load(path, YamlLimits(max_bytes=MAX_FILE_BYTES))
    where = str(path)
    if not isinstance(raw, Mapping):
        raise UserError(f"{where}: a provenance file is a mapping with {' and/or '.join(PROVENANCE_KEYS)}, got "
                        f"{type(raw).__name__}")
    unknown = sorted(set(map(str, raw)) - set(PROVENANCE_KEYS))
    if unknown:
        raise UserError(f"{where}: unknown key(s) {unknown}; a provenance file holds {', '.join(PROVENANCE_KEYS)}")
    return {"training": None if raw.get("training") is None else normalise_training(raw["training"], where,
                                                                                    base=path.parent),
            "claimed": None if raw.get("claimed") is None else normalise_claimed(raw["claimed"], where)}


def training_from_zoo(model_sha256: str) -> dict[str, Any] | None:
    """The ``training`` block of the zoo agent whose card lists ``model_sha256`` for its model.zip, or None.

    The card's recipe file (hashed when it is in this checkout), its seed (``seeds`` where the card lists
    them), its notes as the selection text, init_from and timesteps."""
    from robust_rl.agents.zoo import list_zoo

    for card in list_zoo():
        if (card.get("sha256") or {}).get("model.zip") != model_sha256:
            continue
        where = f"zoo card {card.get('name')}"
        recipe = card.get("recipe_file") or card.get("command") or "unknown"
        block = {"recipe": _recipe(str(recipe)[:200], where, _repo_root()), "source": f"zoo card {card.get('name')}"}
        seeds = card.get("seeds")
        block["seeds"] = [int(s) for s in seeds] if isinstance(seeds, list) and seeds else None
        seed = card.get("seed")
        block["shipped_seed"] = int(seed) if isinstance(seed, int) and not isinstance(seed, bool) else None
        notes = str(card.get("notes") or "").strip()
        block["selection"] = {"how": notes[:_TEXT], "rule": None} if notes else None
        block["init_from"] = card.get("init_from") if isinstance(card.get("init_from"), str) else None
        ts = card.get("timesteps")
        block["timesteps"] = int(ts) if isinstance(ts, int) and not isinstance(ts, bool) else None
        block["notes"] = None if not card.get("command") else f"command: {str(card['command'])[:_TEXT - 9]}"
        return block
    return None


def _repo_root() -> Path:
    return Path(__file__).resolve().parents[2]


# -- external evaluations --------------------------------------------------------------------------------------
def lowest_score(entry: Mapping[str, Any]) -> dict[str, Any]:
    """The entry rescored on the per-seed minimum of its own worst case and every external evaluation.

    Each budget's candidates are ``entry`` (its worst-case returns) and ``external[i]`` (evaluation i, at the
    budgets it lists), scored by ``protocol.score_budgets`` under the entry's protocol version, so nesting and
    the floor apply as they do to the entry. Ties go to the entry. Returns ``{"robust_auc", "budgets" (per
    budget: budget, worst mean, winner per seed), "lowered" (whether any evaluation moved a number),
    "lowered_by" (the indices of the evaluations that won a seed somewhere), "survival" (protocol 4)}``."""
    from robust_rl.leaderboard.protocol import score_budgets

    evals = list(entry.get("external_evaluations") or [])
    cells = []
    for cell in entry["budgets"]:
        b = float(cell["budget"])
        attacks = {"entry": list(cell["worst"]["returns"])}
        for i, ev in enumerate(evals):
            for c in ev["budgets"]:
                if float(c["budget"]) == b:
                    attacks[f"external[{i}]"] = list(c["returns"])
        cells.append({"budget": b, "attacks": attacks})
    blocks, auc, extra = score_budgets(entry["env"], cells, len(entry["seeds"]["attack"]),
                                       version=str(entry["protocol_version"]))
    winners = {w for blk in blocks for w in blk["worst"]["winner_per_seed"]}
    lowered_by = sorted(int(w[len("external["):-1]) for w in winners if w.startswith("external["))
    return {"robust_auc": auc, "lowered": bool(lowered_by), "lowered_by": lowered_by,
            "budgets": [{"budget": blk["budget"], "mean": blk["worst"]["mean"],
                         "winner_per_seed": blk["worst"]["winner_per_seed"]} for blk in blocks], **extra}


def ranking_auc(entry: Mapping[str, Any]) -> float:
    """The robust AUC the board ranks ``entry`` by: its own, or the lowest score when external evaluations exist."""
    if not entry.get("external_evaluations"):
        return float(entry["robust_auc"]["mean"])
    return float(lowest_score(entry)["robust_auc"]["mean"])


# -- the tree an entry is computed from ---------------------------------------------------------------------------
def check_clean_tree(code: Mapping[str, Any], *, quick: bool, allow_dirty: bool) -> None:
    """Refuse a ranked (non-quick) submission from a working tree with uncommitted changes to tracked files
    (``code["dirty"]`` from ``robust_rl.code_version()``), unless ``allow_dirty``. Quick entries are never
    ranked, so they pass; an unknown state (not a git checkout: ``dirty`` None) passes too."""
    if quick or allow_dirty or code.get("dirty") is not True:
        return
    commit = str(code.get("commit") or "?")[:12]
    raise UserError(f"robust_rl's working tree has uncommitted changes (HEAD {commit}), so the entry's commit would "
                    "not reproduce it; commit them first, or pass --allow-dirty for a local experiment (the entry "
                    "is marked dirty and never ranked)")


# -- the threat model an entry records ------------------------------------------------------------------------------
_RECORDED = ("name", "spatial", "temporal", "horizon", "relative", "suite", "budgets")


def recorded_threat(entry: Mapping[str, Any], *, step_budget: str | None = None):
    """The ThreatModel the entry's ``threat_model`` block records (``parse_threat`` on it, budgets for the
    entry's env), or None when the block lacks any of name, spatial, temporal, horizon, relative, suite, budgets.
    A kind block (``kind``: a PR-MDP / NR-MDP track) gives its KindThreat (name, kind, suite, budgets).

    ``step_budget``: used when the block does not record one (entries made before it was recorded); default
    "window". UserError when the block does not parse."""
    from robust_rl.attacks.threat import parse_threat
    from robust_rl.leaderboard.kind_track import recorded

    tm = entry.get("threat_model")
    kind = recorded(tm, entry["env"])  # a kind track's block (PR-MDP, NR-MDP): name, kind, suite, budgets
    if kind is None and (not isinstance(tm, Mapping) or any(k not in tm for k in _RECORDED)):
        return None
    if tm["name"] != entry.get("threat"):
        raise UserError(f"entry {short(entry.get('name'))}: threat_model.name {short(tm['name'])} is not its threat "
                        f"{short(entry.get('threat'))}; resubmit it")
    raw = kind
    if raw is None:
        raw = {k: tm[k] for k in _RECORDED if k != "budgets"}
        raw["budgets"] = {entry["env"]: list(tm["budgets"])}
        raw["step_budget"] = tm.get("step_budget") or step_budget or "window"
    try:
        return parse_threat(json.loads(json.dumps(raw)), default_name=str(tm["name"]),
                            source=f"the threat_model block of {entry.get('name')!r}")
    except UserError as exc:
        raise UserError(f"entry {short(entry.get('name'))}: its threat_model block does not parse "
                        f"({str(exc).splitlines()[0][:200]}); resubmit it") from None


def recorded_names(evals: Sequence[Mapping[str, Any]], indices: Sequence[int]) -> list[str]:
    """``"by (attack)"`` for the evaluations at ``indices`` (what the site and the CLI print)."""
    return [f"{evals[i]['by']} ({evals[i]['attack']})" for i in indices]
