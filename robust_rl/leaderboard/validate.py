"""``check_entry_consistency``: an entry is refused unless a re-run of the protocol could have produced it.

``validate_entry`` (entry.py) checks the schema and the entry's internal arithmetic. This module checks what
a re-run would check, from the per-seed numbers and the protocol alone (nothing the submitter wrote is
trusted beyond the per-seed returns, which only a re-run can check):

- **the track**: ``track`` is ``<env>__<threat>``, the env has normalisation constants and the threat is a
  shipped threat model (``attacks/<threat>.yaml``; ``submit`` passes its own threat file instead);
- **the attack set** of every budget is the threat file's suite plus ``learned`` (the protocol always adds it);
- **the seeds** are the protocol's (``protocol_seeds``) and **the grid** is the threat file's budgets for the env;
- **every summary** is recomputed from its per-seed returns: means, the bootstrap CIs (the protocol's seed
  and resample count), the normalised means, each budget's per-seed worst case (the minimum over the attacks,
  ties to the attack listed first) and its winners, the robust AUC, its per-budget values and its CI; every CI
  is finite, ordered and contains its mean;
- **the cascade** (protocol 4): each budget lists its attacks in ``CASCADE_ORDER`` and its null returns are
  exactly the (attack, seed) pairs the cascade skips at the env's ``R_low``; its ``cascade`` block is recomputed;
- **the flags** are the ones ``robust_rl.eval.flags.curve_flags`` gives on these numbers, plus the effort
  check's flag exactly when the effort block says the worst case moved (and that block is the protocol's:
  budget, factor, seeds, its base worst case recomputed);
- the ``threat_model`` and ``adversary`` blocks say what the threat file and the protocol say, and every
  sha256 field is 64 lowercase hex digits;
- a kind track (``robust_rl.leaderboard.kind_track``: PR-MDP, NR-MDP) is of protocol 4 or later, with α in (0, 1];
  its ``threat_model`` block is the kind block and its adversary the ā adversary's steps.

Each refusal is one line: ``<where>: <field>: <problem>; <fix>`` (a :class:`~robust_rl.errors.UserError`).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from robust_rl.errors import UserError, short

__all__ = ["check_entry_consistency", "recompute", "protocol_attacks", "known_threat", "mean_ci",
           "effort_flag_dict", "CurveCell"]

_TOL = 1e-9
_SHA_RE = re.compile(r"^[0-9a-f]{64}$")
_THREAT_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,99}$")
_THREATS: dict[tuple, Any] = {}  # shipped threat models by (name, mtime, size): a board loads each once


# -- pieces shared with submit --------------------------------------------------------------------------------
def protocol_attacks(threat) -> list[str]:
    """The attacks of every budget cell: the threat model's suite, plus the learned adversary trained against
    the entry (the protocol adds it to every track, whether or not the threat file lists it)."""
    return [n for n in (threat.suite or {}) if n != "learned"] + ["learned"]


HISTORY = Path(__file__).with_name("history")
"""Frozen copies of threat files as older protocols ran them: ``<name>.protocol-<v>.yaml`` holds the track as
every protocol up to v had it (the shipped file holds the current protocol's)."""


def _history_file(name: str, version: Any) -> Path | None:
    """The frozen threat file of track ``name`` for protocol ``version``, or None (the shipped one applies)."""
    try:
        v = int(str(version))
    except ValueError:
        return None
    from robust_rl.leaderboard.protocol import PROTOCOL_VERSION

    if v >= int(PROTOCOL_VERSION):
        return None
    best = None
    for path in HISTORY.glob(f"{name}.protocol-*.yaml"):
        try:
            upto = int(path.stem.rsplit("-", 1)[1])
        except ValueError:
            continue
        if upto >= v and (best is None or upto < best[0]):
            best = (upto, path)
    return None if best is None else best[1]


def known_threat(name: Any, version: Any = None):
    """The threat model of track ``name`` as protocol ``version`` ran it: the shipped ``attacks/<name>.yaml`` for
    the current protocol (or ``version`` None), the frozen copy in ``history/`` for an older one whose grids or
    suite the current protocol changed. UserError when there is no threat model of that name."""
    from robust_rl.attacks.threat import default_folder, load_threat

    known = sorted(p.stem for p in default_folder().glob("*.yaml"))
    if not isinstance(name, str) or not _THREAT_RE.match(name) or name not in known:
        raise UserError(f"unknown threat model {short(name)}: a track's threat is one of {', '.join(known)} "
                        "(attacks/<name>.yaml)")
    path = _history_file(name, version) if version is not None else None
    path = path or default_folder() / f"{name}.yaml"
    st = path.stat()
    key = (str(path), st.st_mtime_ns, st.st_size)
    threat = _THREATS.get(key)
    if threat is None:
        threat = _THREATS[key] = load_threat(path)
    if threat.name != name:
        raise UserError(f"threat file {path.name} names itself {short(threat.name)}: fix its 'name'")
    return threat


def mean_ci(rows: Any, *, n_boot: int | None = None, seed: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The protocol's percentile bootstrap CI of the mean, for every row of ``rows`` (``(..., n)``) at once.

    The same resamples as ``robust_rl.stats.bootstrap_ci`` (``rng.integers(0, n, (n_boot, n))`` from
    ``default_rng(seed)``, linear percentiles), vectorised: equal to ``protocol.summary``'s CI up to float
    rounding (~1e-12), at a fraction of the cost."""
    from robust_rl.leaderboard import protocol as P

    a = np.asarray(rows, dtype=float)
    n = a.shape[-1]
    if n == 1:
        m = a.mean(axis=-1)
        return m, m
    idx = np.random.default_rng(P.SEED if seed is None else seed).integers(0, n, (P.N_BOOT if n_boot is None
                                                                                   else n_boot, n))
    theta = a[..., idx].mean(axis=-1)
    return np.percentile(theta, 2.5, axis=-1), np.percentile(theta, 97.5, axis=-1)


def effort_flag_dict(budget: float, factor: int, n: int, worst: float, worst_more_effort: float) -> dict[str, Any]:
    """The ``effort_sensitive`` flag of an effort check whose worst case moved (on ``n`` seeds)."""
    from robust_rl.eval.flags import EFFORT_TOLERANCE

    return {"flag": "effort_sensitive", "budget": float(budget), "factor": int(factor), "worst": float(worst),
            "worst_more_effort": float(worst_more_effort),
            "message": f"B={budget:g}: {factor}x search effort moves the worst case on {n} seeds from {worst:.1f} "
                       f"to {worst_more_effort:.1f} (> {EFFORT_TOLERANCE:.0%})"}


class CurveCell:
    """What ``robust_rl.eval.flags.curve_flags`` reads of a WorstCaseResult, from per-attack per-seed returns.

    A None return (a pair the protocol-4 cascade skipped) is left out: the per-seed minimum is over the attacks
    that ran, an attack's mean over the seeds it ran on (NaN where none), and ``attack_returns`` has NaN there,
    so a paired CI involving a skipped seed is NaN and never significant."""

    def __init__(self, result: Mapping[str, Any]):
        self.seeds = list(result["seeds"])
        self._attacks = result["attacks"]
        table = np.array(list(result["attacks"].values()), dtype=float)  # None -> NaN
        self.returns = np.min(np.where(np.isnan(table), np.inf, table), axis=0)
        self.mean_return = float(self.returns.mean())
        self._table = table

    def attack_means(self) -> dict[str, float]:
        out = {}
        for n, row in zip(self._attacks, self._table):
            ran = row[~np.isnan(row)]
            out[n] = float(ran.sum() / len(ran)) if len(ran) else math.nan
        return out

    def attack_returns(self) -> dict[str, list[float]]:
        return {n: [math.nan if r is None else r for r in v] for n, v in self._attacks.items()}


# -- recomputation ------------------------------------------------------------------------------------------
def _summaries(rows: Sequence[Sequence[float]], env_id: str) -> list[dict[str, Any]]:
    from robust_rl.leaderboard.normalise import normalise

    a = np.asarray(rows, dtype=float)
    low, high = mean_ci(a)
    means = a.mean(axis=-1)
    return [{"mean": float(means[i]), "ci95": [float(low[i]), float(high[i])], "returns": [float(r) for r in a[i]],
             "normalised": float(normalise(env_id, float(means[i])))} for i in range(a.shape[0])]


def recompute(entry: Mapping[str, Any]) -> dict[str, Any]:
    """``clean``, ``budgets``, ``robust_auc`` and ``flags`` as the protocol computes them from ``entry``'s
    per-seed returns (clean returns, every budget's per-attack returns) and its effort block."""
    from robust_rl.eval.flags import curve_flags
    from robust_rl.leaderboard.protocol import score_budgets, weak_rule

    env_id = entry["env"]
    clean = _summaries([entry["clean"]["returns"]], env_id)[0]
    cells = [{"budget": float(c["budget"]), "attacks": {a: r["returns"] for a, r in c["attacks"].items()}}
             for c in entry["budgets"]]
    budgets, auc, scored = score_budgets(env_id, cells, len(entry["seeds"]["attack"]),
                                         version=str(entry["protocol_version"]),
                                         summarise=lambda rows: _summaries(rows, env_id))
    curve = [(c["budget"], CurveCell({"seeds": entry["seeds"]["attack"], "attacks": c["attacks"]})) for c in cells]
    flags = curve_flags(curve, env_id=env_id, weak_rule=weak_rule(entry["protocol_version"]))
    effort = entry.get("effort")
    if isinstance(effort, Mapping) and effort.get("moved"):
        flags.append(effort_flag_dict(effort["budget"], effort["factor"], len(effort["seeds"]), effort["worst"],
                                      effort["worst_more_effort"]))
    return {"clean": clean, "budgets": budgets, "robust_auc": auc, "flags": flags, **scored}


# -- comparison ---------------------------------------------------------------------------------------------
def _first_difference(have: Any, want: Any, path: str) -> tuple[str, Any, Any] | None:
    """The first place where ``have`` differs from ``want`` (numbers to a relative/absolute 1e-9)."""
    stack = [(have, want, path)]
    while stack:
        a, b, p = stack.pop()
        if isinstance(b, Mapping):
            if not isinstance(a, Mapping) or set(a) != set(b):
                return (p, sorted(a) if isinstance(a, Mapping) else a, sorted(b))
            stack.extend((a[k], b[k], f"{p}.{k}") for k in reversed(list(b)))
        elif isinstance(b, list | tuple):
            if not isinstance(a, list) or len(a) != len(b):
                return (p, a, list(b))
            stack.extend((x, y, f"{p}[{i}]") for i, (x, y) in reversed(list(enumerate(zip(a, b)))))
        elif isinstance(b, bool) or b is None or isinstance(b, str):
            if a != b or type(a) is not type(b):
                return (p, a, b)
        elif isinstance(b, int | float | np.floating | np.integer):
            if isinstance(a, bool) or not isinstance(a, int | float) or not math.isclose(
                    float(a), float(b), rel_tol=_TOL, abs_tol=_TOL):
                return (p, a, b)
        elif a != b:
            return (p, a, b)
    return None


def _refuse(where: str, diff: tuple[str, Any, Any], what: str) -> UserError:
    path, have, want = diff
    return UserError(f"{where}: {path} is {short(have, 60)}, but {what} gives {short(want, 60)}; "
                     "an entry must be what a re-run of the protocol writes: resubmit instead of editing it")


def _finite(entry: Mapping[str, Any], where: str) -> None:
    stack: list[tuple[Any, str]] = [(entry, "")]
    while stack:
        v, p = stack.pop()
        if isinstance(v, float) and not math.isfinite(v):
            raise UserError(f"{where}: {p.lstrip('.') or '(top level)'} is {v!r}: every number of an entry is finite")
        if isinstance(v, Mapping):
            stack.extend((x, f"{p}.{k}") for k, x in v.items())
        elif isinstance(v, list):
            stack.extend((x, f"{p}[{i}]") for i, x in enumerate(v))


def _check_cis(entry: Mapping[str, Any], where: str) -> None:
    named = [("clean", entry["clean"]), ("robust_auc", entry["robust_auc"])]
    for i, cell in enumerate(entry["budgets"]):
        named.append((f"budgets[{i}].worst", cell["worst"]))
        # an attack the cascade skipped on every seed has no mean and no CI (recompute checks that it is so)
        named += [(f"budgets[{i}].attacks.{a}", s) for a, s in cell["attacks"].items() if s.get("mean") is not None]
    for field, s in named:
        low, high = s["ci95"]
        if not (math.isfinite(low) and math.isfinite(high) and low <= s["mean"] <= high):
            raise UserError(f"{where}: {field}.ci95 {short(s['ci95'])} does not contain its mean {s['mean']!r} "
                            "(a CI is finite, low <= mean <= high); resubmit instead of editing the entry")


def _check_effort(entry: Mapping[str, Any], grid: list[float], where: str) -> None:
    from robust_rl.eval.flags import EFFORT_TOLERANCE, effort_moved
    from robust_rl.leaderboard import protocol as P

    effort = entry.get("effort")
    if entry["quick"] or entry["protocol_version"] == "1":
        if effort is not None:
            raise UserError(f"{where}: effort: a {'quick' if entry['quick'] else 'protocol 1'} entry has no effort "
                            "check; remove the block or resubmit")
        return
    if not isinstance(effort, Mapping):
        raise UserError(f"{where}: effort: a full entry of protocol {entry['protocol_version']} has an effort check "
                        "(robust_rl.leaderboard.protocol); resubmit to get one")
    budget = P.effort_budget(grid)
    n = min(P.EFFORT_EPISODES, len(entry["seeds"]["attack"]))
    at = next(c for c in entry["budgets"] if c["budget"] == budget)
    # the base is the effort budget's own per-seed minimum over its attacks (submit's _effort_result), not the
    # nested worst case of protocol 4, which also carries smaller budgets' witnesses; None: a cascade skip
    own = np.array([[math.nan if v is None else v for v in a["returns"][:n]] for a in at["attacks"].values()],
                   dtype=float)
    base = float(np.mean(np.nanmin(own, axis=0)))
    want = {"budget": budget, "factor": P.EFFORT_FACTOR, "seeds": entry["seeds"]["attack"][:n],
            "worst": base,
            "moved": bool(effort_moved(base, float(effort.get("worst_more_effort", math.nan)))),
            "tolerance": EFFORT_TOLERANCE}
    have = {k: effort.get(k) for k in want}
    diff = _first_difference(have, want, "effort")
    if diff is not None:
        raise _refuse(where, diff, "the protocol's effort check on the entry's numbers")
    more = effort.get("attacks_more_effort")
    if not isinstance(more, Mapping) or set(more) != set(at["attacks"]):
        listed = sorted(more) if isinstance(more, Mapping) else more
        raise UserError(f"{where}: effort.attacks_more_effort lists {short(listed)}, not the attacks "
                        f"{sorted(at['attacks'])}; resubmit instead of editing the entry")
    # under the cascade an attack's mean is over the seeds it ran on (None: none), so only the first attack, which
    # runs on every seed, bounds the mean of the per-seed minima
    bound = [next(iter(at["attacks"]))] if P.cascades(entry["protocol_version"]) else list(more)
    if not all(isinstance(v, int | float) and not isinstance(v, bool) or (v is None and k not in bound)
               for k, v in more.items()) or \
            effort["worst_more_effort"] > min(more[k] for k in bound) + _TOL * max(1.0, abs(min(more[k] for k in
                                                                                            bound))):
        raise UserError(f"{where}: effort.worst_more_effort {effort['worst_more_effort']!r} is above the smallest "
                        "attack mean of attacks_more_effort (a mean of per-seed minima is at most every attack's "
                        "mean); resubmit instead of editing the entry")


def _check_blocks(entry: Mapping[str, Any], threat, grid: list[float], where: str) -> None:
    """``threat_model`` and ``adversary``: what submit writes for this threat file and protocol."""
    from robust_rl.leaderboard import kind_track as K
    from robust_rl.leaderboard import protocol as P

    tm = entry.get("threat_model")
    if tm is not None:
        if not isinstance(tm, Mapping):
            raise UserError(f"{where}: threat_model is {short(tm)}, not a mapping; resubmit")
        sha = tm.get("sha256")
        if sha is not None and not (isinstance(sha, str) and _SHA_RE.match(sha)):
            raise UserError(f"{where}: threat_model.sha256 {short(sha)} is not 64 lowercase hex digits")
        want = K.record_want(threat, entry["env"])
        diff = _first_difference({k: tm.get(k) for k in want}, want, "threat_model")
        if diff is not None:
            raise _refuse(where, diff, f"the threat file of {threat.name!r}")
    adv = entry.get("adversary")
    if adv is not None:
        want = K.adversary_want(threat, str(entry.get("protocol_version", P.PROTOCOL_VERSION)), quick=entry["quick"])
        diff = _first_difference(adv, want, "adversary")
        if diff is not None:
            raise _refuse(where, diff, "the protocol")
    for key in ("model_sha256", "obs_norm_sha256"):
        sha = entry.get(key)
        if not (sha is None and key == "obs_norm_sha256") and not (isinstance(sha, str) and _SHA_RE.match(sha)):
            raise UserError(f"{where}: {key} {short(sha)} is not 64 lowercase hex digits")


def _check_cascade(entry: Mapping[str, Any], where: str) -> None:
    """Protocol 4: every budget lists its attacks in the cascade's order, and its null returns are exactly the
    (attack, seed) pairs the cascade skips (``robust_rl.leaderboard.score.cascade_mask`` at ``R_low``)."""
    from robust_rl.leaderboard import protocol as P
    from robust_rl.leaderboard.score import cascade_mask

    threshold = P.cascade_threshold(entry["env"])
    for i, cell in enumerate(entry["budgets"]):
        names = list(cell["attacks"])
        if names != P.cascade_attacks(names):
            raise UserError(f"{where}: budgets[{i}] (B={cell['budget']:g}) lists its attacks as {names}, not in the "
                            f"cascade's order {P.cascade_attacks(names)} (protocol.CASCADE_ORDER); resubmit")
        rows = [cell["attacks"][a]["returns"] for a in names]
        if any(not isinstance(r, list) for r in rows):
            continue  # the schema refuses it
        table = np.array([[math.nan if v is None else v for v in r] for r in rows], dtype=float)
        want = cascade_mask(table, threshold)
        bad = np.argwhere(want != ~np.isnan(table))
        if bad.size:
            k, j = (int(x) for x in bad[0])
            what = "is null, but the cascade runs it (the worst case before it is above" if want[k, j] else \
                "has a return, but the cascade skips it (the worst case before it is at or below"
            raise UserError(f"{where}: budgets[{i}].attacks.{names[k]}.returns[{j}] {what} R_low = {threshold:g}); "
                            "resubmit instead of editing the entry")


def check_entry_consistency(entry: Mapping[str, Any], *, threat=None, where: str = "entry") -> None:
    """Refuse (UserError, one line) an entry that a re-run of the protocol would not write. ``entry`` has passed
    ``validate_entry`` (the schema and its internal arithmetic). ``threat``: the ThreatModel it was run under
    (``submit`` passes its own); default: the shipped ``attacks/<entry['threat']>.yaml``."""
    from robust_rl.leaderboard import kind_track as K
    from robust_rl.leaderboard import protocol as P
    from robust_rl.leaderboard.normalise import constants

    _finite(entry, where)
    if "threat" not in entry:
        raise UserError(f"{where}: no 'threat' field: an entry names its threat model (the track is "
                        "<env>__<threat>); resubmit it")
    try:
        constants(entry["env"])
    except UserError:
        raise UserError(f"{where}: env {short(entry['env'])} has no leaderboard track (no normalisation "
                        "constants in robust_rl/leaderboard/constants.json)") from None
    if threat is None:
        try:
            threat = known_threat(entry["threat"], entry.get("protocol_version"))
        except UserError as exc:
            raise UserError(f"{where}: threat: {exc}") from None
    elif threat.name != entry["threat"]:
        raise UserError(f"{where}: threat {short(entry['threat'])} is not the threat model it was run under "
                        f"({threat.name!r})")
    if entry["track"] != P.track_name(entry["env"], threat.name):
        raise UserError(f"{where}: track {short(entry['track'])} is not env x threat "
                        f"({P.track_name(entry['env'], threat.name)!r})")
    if K.kind_of(threat):  # a kind track: PR-MDP or NR-MDP, from protocol 4, α in (0, 1]
        try:
            K.check_kind_track(threat, entry["env"], entry["protocol_version"])
        except UserError as exc:
            raise UserError(f"{where}: {exc}") from None
    seeds = P.protocol_seeds(quick=bool(entry["quick"]))
    for kind in ("clean", "attack"):
        if list(entry["seeds"][kind]) != seeds[kind]:
            raise UserError(f"{where}: seeds.{kind} are not the protocol's {'quick ' if entry['quick'] else ''}seeds "
                            f"({len(seeds[kind])} from protocol_seeds); resubmit instead of editing the entry")
    try:
        grid = sorted(float(b) for b in threat.budgets_for(entry["env"]))
    except UserError:
        raise UserError(f"{where}: the threat model {threat.name!r} has no budget grid for {entry['env']!r}") from None
    have = [float(c["budget"]) for c in entry["budgets"]]
    if have != grid:
        raise UserError(f"{where}: budgets {short(have)} are not the grid of {threat.name!r} for {entry['env']} "
                        f"({grid}); resubmit instead of editing the entry")
    attacks = set(protocol_attacks(threat))
    for i, cell in enumerate(entry["budgets"]):
        if set(cell["attacks"]) != attacks:
            raise UserError(f"{where}: budgets[{i}] (B={cell['budget']:g}) has attacks {sorted(cell['attacks'])}, "
                            f"not the suite of {threat.name!r} plus learned ({sorted(attacks)}); every attack "
                            "runs at every budget")
    if P.cascades(entry["protocol_version"]):
        _check_cascade(entry, where)
    _check_cis(entry, where)
    _check_blocks(entry, threat, grid, where)
    _check_effort(entry, grid, where)
    want = recompute(entry)
    for key in ("clean", "budgets", "robust_auc", *(("survival",) if "survival" in want else ())):
        if key not in entry:
            raise UserError(f"{where}: protocol {entry['protocol_version']} entries have a {key!r} block; this one "
                            "has none: resubmit it")
        diff = _first_difference(entry[key], want[key], key)
        if diff is not None:
            raise _refuse(where, diff, "recomputing it from the per-seed returns")
    diff = _first_difference(entry["flags"], want["flags"], "flags")
    if diff is not None:
        raise _refuse(where, diff, "robust_rl.eval.flags on the entry's numbers")
