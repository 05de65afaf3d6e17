"""The cross-threat table: each agent's robustness on every track of its env, side by side.

For every env with entries on two or more tracks (e.g. ``Hopper-v5__action-l2l2-h5`` and ``Hopper-v5__pr-mdp``)
and every agent (entry name) with an entry on at least one of them, per track: the entry's robust AUC with its
95% CI (floored at 0 per episode from protocol 4; an older entry's is marked as not floored) and its robust
success rate at the track's middle budget (``protocol.effort_budget`` of the entry's grid, the budget of the
effort check). Where the agent has no entry on a track the cells hold a dash, and so does the success cell of an
entry without a survival block (protocol 3 and earlier). A reader sees whether robustness under one threat
carries over to the other. Quick entries are shown, marked "quick" (they are never ranked).
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping, Sequence
from typing import Any

from robust_rl.leaderboard.protocol import effort_budget

__all__ = ["DASH", "budget_symbol", "cross_threat_tables"]

DASH = "–"


def budget_symbol(entry: Mapping[str, Any]) -> str:
    """How an entry's budgets are written: "α" on a kind track (PR-MDP, NR-MDP), "B" on a windowed δ track."""
    tm = entry.get("threat_model")
    return "α" if isinstance(tm, Mapping) and tm.get("kind") else "B"


def _cell(e: Mapping[str, Any] | None) -> dict[str, Any]:
    """One (agent, track) pair of the table: its AUC (text, CI, the number it sorts by) and middle-budget success."""
    if e is None:
        return {"present": False, "auc": None, "auc_text": DASH, "auc_ci": "", "success": None,
                "success_text": DASH, "note": ""}
    auc = e["robust_auc"]
    grid = [float(b["budget"]) for b in e["budgets"]]
    mid = effort_budget(grid)
    sv = e.get("survival")
    rate = float(sv["success_rate"][grid.index(mid)]) if sv else None
    notes = [*(["quick"] if e["quick"] else []),
             *([] if auc.get("floored") else [f"protocol {e['protocol_version']}: not floored"])]
    return {"present": True, "auc": float(auc["mean"]), "auc_text": f"{auc['mean']:.3f}",
            "auc_ci": "[{:.3f}, {:.3f}]".format(*auc["ci95"]), "success": rate,
            "success_text": DASH if rate is None else f"{rate:.2f} at {budget_symbol(e)}={mid:g}",
            "note": ", ".join(notes)}


def cross_threat_tables(entries: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per env with entries on two or more tracks (sorted by env): ``{"env", "tracks": [{"track", "threat",
    "page"}], "rows": [{"name", "memory", "cells": one per track (``_cell``)}]}``, rows sorted by agent."""
    by_env: dict[str, dict[str, dict[str, Mapping[str, Any]]]] = defaultdict(lambda: defaultdict(dict))
    for e in entries:
        by_env[e["env"]][e["track"]][e["name"]] = e
    out = []
    for env in sorted(by_env):
        tracks = sorted(by_env[env])
        if len(tracks) < 2:
            continue
        names = sorted({n for t in tracks for n in by_env[env][t]})
        rows = []
        for name in names:
            here = [by_env[env][t].get(name) for t in tracks]
            first = next(e for e in here if e is not None)
            rows.append({"name": name, "memory": first.get("prev_action") is True, "cells": [_cell(e) for e in here]})
        out.append({"env": env, "rows": rows,
                    "tracks": [{"track": t, "threat": t.split("__", 1)[1], "page": f"tracks/{t}.html"}
                               for t in tracks]})
    return out
