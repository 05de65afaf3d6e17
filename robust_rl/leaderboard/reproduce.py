"""Does a re-run reproduce an entry? Bit for bit on the entry's own platform, statistically anywhere else.

Every number of an entry is a function of (model, statistics, protocol, code) *and* of the floating-point
platform: another processor's BLAS kernel or another library version rounds float32 products differently, and
chaotic dynamics amplify that. So ``reproduction(old, new)`` compares in one of two modes:

- **same platform** (``robust_rl.platform_info.platform_differences`` is empty): every deterministic field must
  be identical — ``"bit for bit (same platform)"``;
- **platform differs** (or the entry records none): the fields that do not depend on rounding (seeds, hashes,
  the grid, the attack set, the threat model) must still be identical, and each per-seed series (the clean
  returns; per budget, the worst case and each attack) must agree seed by seed within the tolerance of
  ``robust_rl.agents.zoo_card.replay_agreement`` for most seeds, with a mean shift below ``MEAN_SHIFT`` of the
  env's normalisation range — ``"statistically consistent (platform differs: ...)"``.

Both modes report the per-cell differences, so a number edited by hand shows where it was edited.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from robust_rl.agents.zoo_card import AGREEMENT, replay_agreement
from robust_rl.platform_info import describe_differences, platform_differences

__all__ = ["DETERMINISTIC_FIELDS", "EXACT_FIELDS", "MEAN_SHIFT", "compare_entries", "reproduction"]

DETERMINISTIC_FIELDS = ("clean", "budgets", "robust_auc", "flags", "seeds", "model_sha256", "obs_norm_sha256",
                        "threat_model", "effort")
#: Fields that no change of platform may move: they are inputs and bookkeeping, not computed floats.
EXACT_FIELDS = ("seeds", "model_sha256", "obs_norm_sha256", "threat_model", "env", "algo", "threat", "quick",
                "protocol_version")
#: Largest |mean(new - old)| of a per-seed series, in units of the env's normalisation range R_ref - R_low,
#: that a change of platform may cause (a few chaotic seeds diverging); see docs/reproducibility.md.
MEAN_SHIFT = 0.02


def _walk(old: Any, new: Any, path: str, out: list[tuple[str, Any, Any]]) -> None:
    if isinstance(old, dict) and isinstance(new, dict) and old.keys() == new.keys():
        for k in old:
            _walk(old[k], new[k], f"{path}/{k}", out)
    elif isinstance(old, list) and isinstance(new, list) and len(old) == len(new):
        for i, (a, b) in enumerate(zip(old, new)):
            _walk(a, b, f"{path}/{i}", out)
    elif old != new:
        out.append((path, old, new))


def compare_entries(old: dict[str, Any], new: dict[str, Any], fields=DETERMINISTIC_FIELDS) -> dict[str, Any]:
    """Exact comparison of ``fields``.

    Returns ``{"identical": bool, "within_1e-9": bool, "differences": [(path, old, new), ...] (first 20),
    "n_differences", "max_rel_diff"}``: ``identical`` means bit for bit; ``within_1e-9`` that every differing
    number agrees to a relative 1e-9 (floating-point noise of a non-bit-exact code path, reported as such).
    """
    diffs: list[tuple[str, Any, Any]] = []
    for key in fields:
        _walk(old.get(key), new.get(key), key, diffs)
    rel = 0.0
    numeric = True
    for _, a, b in diffs:
        if isinstance(a, int | float) and isinstance(b, int | float) and not isinstance(a, bool):
            rel = max(rel, abs(a - b) / max(abs(a), abs(b), 1e-300))
        else:
            numeric = False
    return {"identical": not diffs, "within_1e-9": numeric and rel <= 1e-9, "differences": diffs[:20],
            "n_differences": len(diffs), "max_rel_diff": rel if numeric else None}


def _series(entry: dict[str, Any]) -> dict[str, list[float]]:
    """Every per-seed series of an entry, keyed ``clean``, ``B=<b>/worst``, ``B=<b>/<attack>``."""
    out = {"clean": list(entry["clean"]["returns"])}
    for cell in entry["budgets"]:
        b = f"B={float(cell['budget']):g}"
        out[f"{b}/worst"] = list(cell["worst"]["returns"])
        for name, res in cell["attacks"].items():
            out[f"{b}/{name}"] = list(res["returns"])
    return out


def _statistical(old: dict[str, Any], new: dict[str, Any], unit: float) -> tuple[bool, list[dict[str, Any]]]:
    a, b = _series(old), _series(new)
    cells: list[dict[str, Any]] = []
    ok = set(a) == set(b)
    for key in sorted(set(a) | set(b)):
        if key not in a or key not in b or len(a[key]) != len(b[key]):
            cells.append({"cell": key, "ok": False, "reason": "missing or of another length in one of the two"})
            ok = False
            continue
        v = replay_agreement(b[key], a[key], unit)
        d = np.asarray(b[key], dtype=float) - np.asarray(a[key], dtype=float)
        off = [int(s) for s, x in zip(old["seeds"]["clean" if key == "clean" else "attack"], d)
               if abs(x) > v["tolerance"]]
        cell_ok = v["ok"] and abs(v["mean_shift"]) <= MEAN_SHIFT
        cells.append({"cell": key, "ok": bool(cell_ok), "within": v["within"], "mean_shift": v["mean_shift"],
                      "max_abs_diff": v["max_abs_diff"], "seeds_beyond_tolerance": off})
        ok = ok and cell_ok
    return ok, cells


def reproduction(old: dict[str, Any], new: dict[str, Any]) -> dict[str, Any]:
    """Compare a re-run ``new`` with the stored entry ``old``; see the module docstring for the two modes.

    Returns ``{"ok", "mode": "same platform" | "platform differs", "platform": one line, "exact": the
    compare_entries result over every deterministic field, "inputs": the same over EXACT_FIELDS, "cells": per
    per-seed series (statistical mode only)}``."""
    from robust_rl.leaderboard.normalise import constants

    exact = compare_entries(old, new)
    inputs = compare_entries(old, new, EXACT_FIELDS)
    diffs = platform_differences(old.get("platform"), new.get("platform"))
    if not diffs:
        return {"ok": exact["identical"] or exact["within_1e-9"], "mode": "same platform", "platform": "",
                "exact": exact, "inputs": inputs, "cells": []}
    c = constants(old["env"])
    stat_ok, cells = _statistical(old, new, float(c["r_ref"] - c["r_low"]))
    return {"ok": bool(inputs["identical"] and stat_ok), "mode": "platform differs",
            "platform": describe_differences(old.get("platform"), new.get("platform")), "exact": exact,
            "inputs": inputs, "cells": cells, "tolerance": {**AGREEMENT, "mean_shift": MEAN_SHIFT}}


def format_reproduction(res: dict[str, Any], label: str) -> str:
    """What ``leaderboard verify`` prints: the verdict on the first line, then the per-cell differences."""
    exact = res["exact"]
    if res["mode"] == "same platform":
        if exact["identical"]:
            return (f"{label}: reproduced bit for bit (same platform): clean, every budget's per-attack and "
                    "worst-case returns, robust AUC, flags, seeds, hashes")
        first = exact["differences"][0]
        if exact["within_1e-9"]:
            return (f"{label}: reproduced to a relative 1e-9 (same platform; {exact['n_differences']} number(s) "
                    f"differ by float noise, max relative difference {exact['max_rel_diff']:.1e}; first: {first[0]})")
        return (f"{label}: NOT reproduced (same platform): {exact['n_differences']} difference(s); first: "
                f"{first[0]}: {first[1]!r} -> {first[2]!r}")
    head = f"platform differs: {res['platform']}"
    if not res["inputs"]["identical"]:
        first = res["inputs"]["differences"][0]
        return (f"{label}: NOT reproduced ({head}): inputs that no platform changes differ; first: {first[0]}: "
                f"{first[1]!r} -> {first[2]!r}")
    bad = [c for c in res["cells"] if not c["ok"]]
    lines = [f"{label}: " + ("statistically consistent" if res["ok"] else "NOT reproduced") + f" ({head}): "
             f"{len(res['cells']) - len(bad)} of {len(res['cells'])} per-seed series agree (at least "
             f"{res['tolerance']['min_fraction']:.0%} of seeds within {res['tolerance']['seed_tol']:g} of the env's "
             f"range, mean shift at most {res['tolerance']['mean_shift']:g}); {exact['n_differences']} number(s) "
             "differ from the entry"]
    for c in res["cells"]:
        if "within" not in c:
            lines.append(f"  {c['cell']}: {c['reason']}")
            continue
        mark = "ok " if c["ok"] else "BAD"
        off = c["seeds_beyond_tolerance"]
        within = "n/a" if c["within"] is None else f"{c['within']:.0%}"
        lines.append(f"  {mark} {c['cell']:<18} within {within}, mean shift {c['mean_shift']:+.2e}, "
                     f"max |diff| {c['max_abs_diff']:.3g}" + (f", seeds beyond tolerance: {off[:8]}" if off else ""))
    return "\n".join(lines)
