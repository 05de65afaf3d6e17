"""Synthetic leaderboard entries that a re-run of the protocol could have written (for the board's tests).

``protocol_entry`` takes the per-seed returns a test cares about, for a subset of the suite, and fills in what
``check_entry_consistency`` requires of a real entry: every attack of the threat's suite plus ``learned`` at
every budget of the threat's grid (the missing ones weaker than every given attack, so the worst case and its
winners are unchanged), the flags ``curve_flags`` gives on those numbers, and the effort block of a full entry
(its worst case unmoved). Under protocol 4 the attacks are listed in the cascade's order and the (attack, seed)
pairs the cascade skips (the worst case before it at or below the env's R_low) are null, as ``submit`` writes them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from robust_rl.leaderboard import assemble_entry
from robust_rl.leaderboard import protocol as P
from robust_rl.leaderboard.validate import known_threat, protocol_attacks, recompute

SHA = "ab" * 32


def protocol_entry(name: str, *, env_id: str, quick: bool, clean_returns: Sequence[float],
                   cells: Sequence[Mapping], algo: str = "ppo", threat: str = P.DEFAULT_THREAT,
                   pad: float = 200.0) -> dict:
    """``cells``: ``[{"budget": B, "attacks": {name: [return per attack seed]}}]`` on the threat's grid."""
    from robust_rl.leaderboard.score import cascade_mask

    tm = known_threat(threat)
    seeds = P.protocol_seeds(quick=quick)
    suite = protocol_attacks(tm)
    cascade = P.cascades(P.PROTOCOL_VERSION)
    full = []
    for cell in cells:
        given = {a: [float(r) for r in rs] for a, rs in cell["attacks"].items()}
        top = np.max(np.array(list(given.values())), axis=0) + pad  # weaker than every given attack
        attacks = {**given, **{a: list(top) for a in suite if a not in given}}
        if cascade:  # the cascade's order, and null where it skips a seed
            names = P.cascade_attacks(attacks)
            run = cascade_mask([attacks[a] for a in names], P.cascade_threshold(env_id))
            attacks = {a: [r if ok else None for r, ok in zip(attacks[a], run[k])] for k, a in enumerate(names)}
        full.append({"budget": float(cell["budget"]), "attacks": attacks})
    entry = assemble_entry(name=name, env_id=env_id, algo=algo, threat=tm.name, model_sha256=SHA,
                           obs_norm_sha256=None, quick=quick, seeds=seeds, clean_returns=list(clean_returns),
                           cells=full, flags=[], versions={"robust_rl": "0.1.0"}, commit="0" * 40)
    if not quick:
        budget = P.effort_budget([c["budget"] for c in full])
        at = next(b for b in entry["budgets"] if b["budget"] == budget)
        n = min(P.EFFORT_EPISODES, len(seeds["attack"]))
        own = np.array([s["returns"][:n] for s in at["attacks"].values()], dtype=float)  # None -> NaN
        worst = float(np.mean(np.nanmin(own, axis=0)))  # the budget's own per-seed minimum (submit's)

        def ran_mean(rs):
            ran = [r for r in rs if r is not None]
            return float(np.mean(ran)) if ran else None

        entry["effort"] = {"budget": budget, "factor": P.EFFORT_FACTOR, "seeds": seeds["attack"][:n],
                           "worst": worst, "worst_more_effort": worst, "moved": False, "tolerance": 0.05,
                           "attacks_more_effort": {a: ran_mean(s["returns"][:n]) for a, s in at["attacks"].items()}}
    else:
        entry["effort"] = None
    entry["flags"] = recompute(entry)["flags"]
    return entry
