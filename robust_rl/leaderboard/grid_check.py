"""Whether a track's budget grid separates its agents: per budget, the spread of the agents' robust success rates.

A grid budget ranks something only if the agents' success rates differ there. One where every agent survives
every attack seed (all at 100%), or none survives any (all at 0%), adds the same to every agent's score and
says nothing about which is more robust. ``grid_separation`` reads the committed entries' own ``survival``
blocks (protocol 4 and later, full entries only: quick entries have 3 seeds), grouped by track and protocol
version (an older protocol's grid is another grid), and reports per budget the lowest and highest success
rate, which agents sit at each end, and whether the budget separates them.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Mapping
from typing import Any

__all__ = ["grid_separation", "separation_notes"]


def _rates(entry: Mapping[str, Any]) -> list[tuple[float, float]] | None:
    """``[(budget, success rate)]`` of a full entry that records them, else None."""
    survival = entry.get("survival")
    if entry.get("quick") or not isinstance(survival, Mapping) or "success_rate" not in survival:
        return None
    return [(float(c["budget"]), float(r)) for c, r in zip(entry["budgets"], survival["success_rate"], strict=True)]


def grid_separation(entries: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One row per (track, protocol version, budget) over the full entries that record success rates.

    Each row: ``track``, ``protocol_version``, ``budget`` (and its ``symbol``: α on a kind track, else B),
    ``agents`` (how many entries), ``lowest`` and
    ``highest`` (success rates), ``at_lowest`` / ``at_highest`` (entry names, sorted), and ``separates``
    (at least two agents and ``lowest < highest``). Rows are sorted by track, version, budget."""
    from robust_rl.leaderboard.cross_threat import budget_symbol

    groups: dict[tuple[str, str], dict[float, dict[str, float]]] = defaultdict(lambda: defaultdict(dict))
    symbols: dict[str, str] = {}
    for e in entries:
        rates = _rates(e)
        if rates is None:
            continue
        symbols[str(e["track"])] = budget_symbol(e)
        for b, r in rates:
            groups[(str(e["track"]), str(e["protocol_version"]))][b][str(e["name"])] = r
    rows = []
    for (track, version), by_budget in sorted(groups.items()):
        for b in sorted(by_budget):
            rate = by_budget[b]
            lo, hi = min(rate.values()), max(rate.values())
            rows.append({"track": track, "protocol_version": version, "budget": b, "symbol": symbols[track],
                         "agents": len(rate),
                         "lowest": lo, "highest": hi,
                         "at_lowest": sorted(n for n, r in rate.items() if r == lo),
                         "at_highest": sorted(n for n, r in rate.items() if r == hi),
                         "separates": len(rate) >= 2 and lo < hi})
    return rows


def separation_notes(rows: Iterable[Mapping[str, Any]], track: str) -> list[str]:
    """One line per budget of ``track`` that separates nothing, saying why (for ``leaderboard list``); one line
    for a protocol version with a single agent, where no budget can."""
    out, single = [], set()
    for r in rows:
        if r["track"] != track or r["separates"]:
            continue
        v = r["protocol_version"]
        if r["agents"] < 2:
            if v not in single:
                single.add(v)
                out.append(f"protocol {v} has one agent: no budget can separate agents yet")
            continue
        out.append(f"{r['symbol']}={r['budget']:g} (protocol {v}) separates no agents: all {r['agents']} at "
                   f"{r['lowest']:.0%} success")
    return out
