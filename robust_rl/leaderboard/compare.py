"""Two entries of one track side by side: is agent A (say, hardened) more robust than agent B (its vanilla)?

``compare_entries_pair(a, b)`` reads only the entries (nothing is re-run). Both must be on the same track,
with the same attack seeds and budget grid, so every difference is paired by seed:

- ``clean``: both means and ``a / b`` (``within_10pct``: a at most 10% of |b| below b; a higher clean return passes);
- ``auc``: both robust AUCs, ``a / b`` where b's is positive, and the paired bootstrap CI of the per-seed
  AUC difference (``a_i − b_i``, the per-seed mean of normalised worst cases over the grid);
- ``budgets``: per budget, both worst-case means, ``a / b``, the paired CI of the difference, and both
  degradations ``clean − worst`` and their ratio;
- ``middle``: the same at the grid's middle budget (``protocol.effort_budget``);
- ``poi``: the probability of improvement P(A > B) under the worst case over the grid (rliable's definition,
  ``robust_rl.stats.profiles``), with its CI;
- ``floored``: the bounded score of protocol 4 for both, whatever protocol the entries ran under (each
  episode's normalised worst case floored at 0, ``robust_rl.leaderboard.score.floored``): the floored AUC of
  each, ``a / b``, its paired CI, and per budget the robust success rates (worst case ≥ the env's failure
  return), their paired difference and its bootstrap CI;
- ``targets``: the hardening targets read off the above —
  - ``floored_auc_target``: A's floored AUC ≥ ``AUC_TARGET[env]`` × B's (2× on the MuJoCo tracks, 1.3× on
    LunarLander and BipedalWalker);
  - ``success_not_below``: at no budget is A's success rate significantly below B's (the paired CI of the
    difference lies wholly below 0);
  - ``clean_within_10pct``; ``hardening_met``: all three;
  - the older readings, kept for protocol-3 entries: ``auc_2x`` (robust AUC ≥ 2× B's, B's AUC positive), else
    ``middle_worst_2x`` (worst case at the middle budget ≥ 2× B's, B's positive) or ``middle_half_degradation``
    (degradation at most half of B's), any of which sets ``robustness_met``.

``median_entry(entries)`` picks, of several seeds of one agent, the entry with the median floored AUC (the
lower median of an even count): the seed the hardening targets are judged on.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from robust_rl.errors import UserError
from robust_rl.eval.flags import failure_return
from robust_rl.leaderboard import protocol as P
from robust_rl.leaderboard.cross_threat import budget_symbol
from robust_rl.leaderboard.normalise import normalise
from robust_rl.leaderboard.score import floored
from robust_rl.stats import bootstrap_ci

__all__ = ["AUC_TARGET", "compare_entries_pair", "format_comparison", "floored_auc", "median_entry"]

AUC_TARGET = {"Hopper-v5": 2.0, "Walker2d-v5": 2.0, "HalfCheetah-v5": 2.0, "LunarLanderContinuous-v3": 1.3,
              "BipedalWalker-v3": 1.3}
"""The hardened agent's floored robust AUC, as a multiple of its vanilla's, that hardening aims for per env."""
DEFAULT_AUC_TARGET = 2.0


def _worst(entry: dict[str, Any]) -> np.ndarray:
    """The entry's per-budget per-seed worst-case returns, (budgets, seeds)."""
    return np.array([x["worst"]["returns"] for x in entry["budgets"]], dtype=float)


def _nested(worst: np.ndarray) -> np.ndarray:
    """The running minimum over ascending budgets (protocol 4's nested worst case; a no-op on its entries)."""
    return np.minimum.accumulate(worst, axis=0)


def floored_auc(entry: dict[str, Any]) -> float:
    """The entry's robust AUC under protocol 4's score, computed from its worst case: nested over budgets, each
    episode's normalised return floored at 0."""
    return float(floored(normalise(entry["env"], _nested(_worst(entry)))).mean())


def median_entry(entries: list[dict[str, Any]]) -> dict[str, Any]:
    """Of several entries (seeds of one agent, on one track), the one with the median floored AUC; the lower
    median of an even count. Ties keep the order given."""
    if not entries:
        raise UserError("median_entry needs at least one entry")
    tracks = {e["track"] for e in entries}
    if len(tracks) > 1:
        raise UserError(f"entries of several tracks {sorted(tracks)}: take the median of one agent on one track")
    order = sorted(range(len(entries)), key=lambda i: floored_auc(entries[i]))
    return entries[order[(len(order) - 1) // 2]]


def _ratio(a: float, b: float) -> float | None:
    return float(a / b) if b > 0 and a >= 0 else None


def _paired(diff: np.ndarray) -> list[float]:
    lo, hi = bootstrap_ci(np.asarray(diff, dtype=float), np.mean, n_boot=P.N_BOOT, seed=P.SEED)
    return [float(lo), float(hi)]


def compare_entries_pair(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    """A against B (see the module doc). ValueError names what differs if they are not comparable."""
    from robust_rl.stats.profiles import probability_of_improvement

    if a["track"] != b["track"]:
        raise UserError(f"{a['name']} is on {a['track']} and {b['name']} on {b['track']}: compare entries of one "
                         "track")
    grid_a, grid_b = [x["budget"] for x in a["budgets"]], [x["budget"] for x in b["budgets"]]
    if grid_a != grid_b:
        raise UserError(f"budget grids differ ({grid_a} vs {grid_b}): resubmit both on the track's current grid")
    if a["seeds"]["attack"] != b["seeds"]["attack"]:
        raise UserError(f"{a['name']} and {b['name']} were attacked on different seeds (a quick and a full entry?): "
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
               "clean_within_10pct": clean_a >= clean_b - 0.1 * abs(clean_b)}  # no loss of over 10%; a gain passes
    targets["robustness_met"] = any(targets[k] for k in ("auc_2x", "middle_worst_2x", "middle_half_degradation"))
    fl = _floored_block(env, grid_a, _nested(wa), _nested(wb))
    target = AUC_TARGET.get(env, DEFAULT_AUC_TARGET)
    targets["floored_auc_target"] = fl["auc"]["ratio"] is not None and fl["auc"]["ratio"] >= target
    targets["success_not_below"] = not any(x["significantly_below"] for x in fl["success"])
    targets["hardening_met"] = (targets["floored_auc_target"] and targets["success_not_below"]
                                and targets["clean_within_10pct"])
    fl["auc"]["target"] = target
    return {"a": a["name"], "b": b["name"], "track": a["track"], "symbol": budget_symbol(a),
            "quick": bool(a["quick"] or b["quick"]),
            "seeds": len(a["seeds"]["attack"]),
            "clean": {"a": clean_a, "b": clean_b, "ratio": _ratio(clean_a, clean_b),
                      "within_10pct": targets["clean_within_10pct"]},
            "auc": {"a": auc_a, "b": auc_b, "ratio": auc_ratio, "diff_ci95": _paired(na.mean(0) - nb.mean(0))},
            "budgets": budgets, "middle": middle, "poi": poi, "floored": fl, "targets": targets}


def _floored_block(env: str, grid: list[float], wa: np.ndarray, wb: np.ndarray) -> dict[str, Any]:
    """Floored AUCs and robust success rates of A and B from their nested worst cases, with paired CIs."""
    fa, fb = floored(normalise(env, wa)), floored(normalise(env, wb))
    auc_a, auc_b = float(fa.mean()), float(fb.mean())
    out: dict[str, Any] = {"auc": {"a": auc_a, "b": auc_b, "ratio": _ratio(auc_a, auc_b),
                                   "diff_ci95": _paired(fa.mean(0) - fb.mean(0))}, "success": []}
    fail = failure_return(env)
    out["failure_return"] = fail
    if fail is None:  # no failure return: no success rate to compare
        return out
    sa, sb = (wa >= fail).astype(float), (wb >= fail).astype(float)
    for k, B in enumerate(grid):
        ci = _paired(sa[k] - sb[k])
        out["success"].append({"budget": float(B), "a": float(sa[k].mean()), "b": float(sb[k].mean()),
                               "diff_ci95": ci, "significantly_below": bool(ci[1] < 0)})
    return out


def _x(v: float | None) -> str:
    return "–" if v is None else f"{v:.2f}×"


def format_comparison(c: dict[str, Any]) -> str:
    """Markdown: the comparison's table and targets (budgets written α on a kind track)."""
    sym = c.get("symbol", "B")
    lines = [f"**{c['a']} vs {c['b']}** on {c['track']} ({c['seeds']} attack seeds"
             + (", quick entries: smoke test" if c["quick"] else "") + ")", "",
             "| | " + c["a"] + " | " + c["b"] + " | ratio | A − B [95% CI] |", "|---|---:|---:|---:|---:|",
             f"| clean | {c['clean']['a']:.1f} | {c['clean']['b']:.1f} | {_x(c['clean']['ratio'])} | |",
             f"| robust AUC | {c['auc']['a']:.3f} | {c['auc']['b']:.3f} | {_x(c['auc']['ratio'])} | "
             f"[{c['auc']['diff_ci95'][0]:+.3f}, {c['auc']['diff_ci95'][1]:+.3f}] |"]
    for x in c["budgets"]:
        lines.append(f"| worst {sym}={x['budget']:g} | {x['worst_a']:.1f} | {x['worst_b']:.1f} | {_x(x['ratio'])} | "
                     f"[{x['diff_ci95'][0]:+.1f}, {x['diff_ci95'][1]:+.1f}] |")
    p, t, m = c["poi"], c["targets"], c["middle"]
    lines += ["", f"P({c['a']} > {c['b']}) under the worst case over the grid: {p['poi']:.2f} "
                  f"[{p['ci_low']:.2f}, {p['ci_high']:.2f}].",
              f"Middle budget {sym}={m['budget']:g}: degradation {m['degradation_a']:.1f} vs {m['degradation_b']:.1f} "
              f"({_x(m['degradation_ratio'])}).",
              "", *_format_floored(c), "",
              "Targets: " + ", ".join(f"{k} {'yes' if v else 'no'}" for k, v in t.items()) + "."]
    return "\n".join(lines)


def _format_floored(c: dict[str, Any]) -> list[str]:
    f, t = c["floored"], c["targets"]
    lines = [f"Floored robust AUC (each episode's normalised worst case floored at 0): {f['auc']['a']:.3f} vs "
             f"{f['auc']['b']:.3f} ({_x(f['auc']['ratio'])}; target {f['auc']['target']:g}×: "
             f"{'met' if t['floored_auc_target'] else 'missed'}), A − B "
             f"[{f['auc']['diff_ci95'][0]:+.3f}, {f['auc']['diff_ci95'][1]:+.3f}]."]
    if f["success"]:
        lines += ["", f"| robust success (worst ≥ {f['failure_return']:g}) | " + c["a"] + " | " + c["b"]
                  + " | A − B [95% CI] |", "|---|---:|---:|---:|"]
        sym = c.get("symbol", "B")
        lines += [f"| {sym}={x['budget']:g} | {x['a']:.2f} | {x['b']:.2f} | [{x['diff_ci95'][0]:+.2f}, "
                  f"{x['diff_ci95'][1]:+.2f}]{' below' if x['significantly_below'] else ''} |" for x in f["success"]]
    return lines
