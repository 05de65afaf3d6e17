"""Two entries of one track side by side: is agent A (say, hardened) more robust than agent B (its vanilla)?

``compare_entries_pair(a, b)`` reads only the entries (nothing is re-run). Both must be on the same track,
with the same attack seeds and budget grid, so every difference is paired by seed:

- ``clean``: both means and ``a / b`` (``within_10pct``: |a − b| ≤ 10% of |b|);
- ``auc``: both robust AUCs, ``a / b`` where b's is positive, and the paired bootstrap CI of the per-seed
  AUC difference (``a_i − b_i``, the per-seed mean of normalised worst cases over the grid);
- ``budgets``: per budget, both worst-case means, ``a / b``, the paired CI of the difference, and both
  degradations ``clean − worst`` and their ratio;
- ``middle``: the same at the grid's middle budget (``protocol.effort_budget``);
- ``poi``: the probability of improvement P(A > B) under the worst case over the grid (rliable's definition,
  ``robust_rl.eval.profiles``), with its CI;
- ``targets``: the hardening issue's targets read off the above — ``auc_2x`` (robust AUC ≥ 2× B's, B's AUC
  positive), else ``middle_worst_2x`` (worst case at the middle budget ≥ 2× B's, B's positive) or
  ``middle_half_degradation`` (degradation at most half of B's); ``clean_within_10pct``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from robust_rl.eval.stats import bootstrap_ci
from robust_rl.leaderboard import protocol as P
from robust_rl.leaderboard.normalise import normalise

__all__ = ["compare_entries_pair", "format_comparison"]


def _ratio(a: float, b: float) -> float | None:
    return float(a / b) if b > 0 and a >= 0 else None


def _paired(diff: np.ndarray) -> list[float]:
    lo, hi = bootstrap_ci(np.asarray(diff, dtype=float), np.mean, n_boot=P.N_BOOT, seed=P.SEED)
    return [float(lo), float(hi)]


def compare_entries_pair(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    """A against B (see the module doc). ValueError names what differs if they are not comparable."""
    from robust_rl.eval.profiles import probability_of_improvement

    if a["track"] != b["track"]:
        raise ValueError(f"{a['name']} is on {a['track']} and {b['name']} on {b['track']}: compare entries of one "
                         "track")
    grid_a, grid_b = [x["budget"] for x in a["budgets"]], [x["budget"] for x in b["budgets"]]
    if grid_a != grid_b:
        raise ValueError(f"budget grids differ ({grid_a} vs {grid_b}): resubmit both on the track's current grid")
    if a["seeds"]["attack"] != b["seeds"]["attack"]:
        raise ValueError(f"{a['name']} and {b['name']} were attacked on different seeds (a quick and a full entry?): "
                         "compare entries of the same kind")
    env = a["env"]
    clean_a, clean_b = float(a["clean"]["mean"]), float(b["clean"]["mean"])
    wa = np.array([x["worst"]["returns"] for x in a["budgets"]], dtype=float)  # (budgets, seeds)
    wb = np.array([x["worst"]["returns"] for x in b["budgets"]], dtype=float)
    na, nb = normalise(env, wa), normalise(env, wb)
    auc_a, auc_b = float(a["robust_auc"]["mean"]), float(b["robust_auc"]["mean"])
    budgets = []
    for k, B in enumerate(grid_a):
        ma, mb = float(wa[k].mean()), float(wb[k].mean())
        da, db = clean_a - ma, clean_b - mb
        budgets.append({"budget": float(B), "worst_a": ma, "worst_b": mb, "ratio": _ratio(ma, mb),
                        "diff_ci95": _paired(wa[k] - wb[k]), "degradation_a": da, "degradation_b": db,
                        "degradation_ratio": float(da / db) if db > 0 else None})
    mid = P.effort_budget(grid_a)
    middle = next(x for x in budgets if x["budget"] == mid)
    poi = probability_of_improvement(na, nb, n_boot=P.N_BOOT, seed=P.SEED)
    auc_ratio = _ratio(auc_a, auc_b)
    deg = middle["degradation_ratio"]
    targets = {"auc_2x": auc_ratio is not None and auc_ratio >= 2.0,
               "middle_worst_2x": middle["ratio"] is not None and middle["ratio"] >= 2.0,
               "middle_half_degradation": deg is not None and deg <= 0.5,
               "clean_within_10pct": abs(clean_a - clean_b) <= 0.1 * abs(clean_b)}
    targets["robustness_met"] = any(targets[k] for k in ("auc_2x", "middle_worst_2x", "middle_half_degradation"))
    return {"a": a["name"], "b": b["name"], "track": a["track"], "quick": bool(a["quick"] or b["quick"]),
            "seeds": len(a["seeds"]["attack"]),
            "clean": {"a": clean_a, "b": clean_b, "ratio": _ratio(clean_a, clean_b),
                      "within_10pct": targets["clean_within_10pct"]},
            "auc": {"a": auc_a, "b": auc_b, "ratio": auc_ratio, "diff_ci95": _paired(na.mean(0) - nb.mean(0))},
            "budgets": budgets, "middle": middle, "poi": poi, "targets": targets}


def _x(v: float | None) -> str:
    return "–" if v is None else f"{v:.2f}×"


def format_comparison(c: dict[str, Any]) -> str:
    """Markdown: the comparison's table and targets."""
    lines = [f"**{c['a']} vs {c['b']}** on {c['track']} ({c['seeds']} attack seeds"
             + (", quick entries: smoke test" if c["quick"] else "") + ")", "",
             "| | " + c["a"] + " | " + c["b"] + " | ratio | A − B [95% CI] |", "|---|---:|---:|---:|---:|",
             f"| clean | {c['clean']['a']:.1f} | {c['clean']['b']:.1f} | {_x(c['clean']['ratio'])} | |",
             f"| robust AUC | {c['auc']['a']:.3f} | {c['auc']['b']:.3f} | {_x(c['auc']['ratio'])} | "
             f"[{c['auc']['diff_ci95'][0]:+.3f}, {c['auc']['diff_ci95'][1]:+.3f}] |"]
    for x in c["budgets"]:
        lines.append(f"| worst B={x['budget']:g} | {x['worst_a']:.1f} | {x['worst_b']:.1f} | {_x(x['ratio'])} | "
                     f"[{x['diff_ci95'][0]:+.1f}, {x['diff_ci95'][1]:+.1f}] |")
    p, t, m = c["poi"], c["targets"], c["middle"]
    lines += ["", f"P({c['a']} > {c['b']}) under the worst case over the grid: {p['poi']:.2f} "
                  f"[{p['ci_low']:.2f}, {p['ci_high']:.2f}].",
              f"Middle budget B={m['budget']:g}: degradation {m['degradation_a']:.1f} vs {m['degradation_b']:.1f} "
              f"({_x(m['degradation_ratio'])}).",
              "Targets: " + ", ".join(f"{k} {'yes' if v else 'no'}" for k, v in t.items()) + "."]
    return "\n".join(lines)
