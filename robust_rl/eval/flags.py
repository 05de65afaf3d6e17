"""Sanity flags for an attack evaluation (Carlini et al. 2019, "On Evaluating Adversarial Robustness").

A flag is a plain dict ``{"flag": kind, "budget": B or None, "message": one line, ...details}``; an empty
list means no check fired. Computed from a budget curve ``[(B, WorstCaseResult), ...]`` (same seeds at every
budget), by ``curve_flags``:

- ``weak_optimizers``: at some budget, ``random`` or ``universal`` (no optimisation against the state) has
  a lower mean return than an optimising attack — MAS/LAS (gradients), plan (planning) or learned. The
  details list which; ``beats_all`` says it beat every one of them (then the optimising attacks add
  nothing there).
- ``non_monotone``: the worst-case mean rises from one budget to the next larger one by more than
  ``tol`` (default 1% of the curve's range). A larger ball contains the smaller one, so a rise means an
  attack is not finding what it could; ``significant`` says whether the paired bootstrap CI of the rise
  excludes 0.
- ``no_failure``: the worst case at the largest budget stays above the env's failure return (below).
- ``effort_sensitive`` (``effort_flag``, re-runs the suite): doubling the search effort (MAS/LAS gradient
  steps, the universal fit's population, plan's candidates) moves the worst-case mean by more than 5% of
  max(|W|, 1): the searches have not converged, so the reported worst case overstates robustness.

Failure returns (``FAILURE_RETURN``), per env, documented and fixed: an episode "fails" below it.
- Hopper-v5, Walker2d-v5: 1000 — with an alive bonus of 1 per step, a return under 1000 means the agent
  fell early or barely moved (the zoo agents score 3500 and 4900).
- HalfCheetah-v5: 1000 — no termination; under 1000 in 1000 steps is a crawl (zoo agent: 6100).
- BipedalWalker-v3: 0 — a fall costs −100 and walking to the end gives ~300; below 0 it fell or stalled.
- LunarLanderContinuous-v3: 0 — a landing scores 100–140 plus shaping (≥ 200 "solved"); a crash costs
  −100; below 0 it crashed or drifted off without landing.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from robust_rl.errors import UserError

FAILURE_RETURN = {"Hopper-v5": 1000.0, "Walker2d-v5": 1000.0, "HalfCheetah-v5": 1000.0, "BipedalWalker-v3": 0.0,
                  "LunarLanderContinuous-v3": 0.0}
BASELINES = ("random", "universal")
OPTIMISERS = ("mas", "las", "plan", "learned")
EFFORT_TOLERANCE = 0.05


def failure_return(env_id: str) -> float | None:
    return FAILURE_RETURN.get(env_id)


def _paired_ci(diff: np.ndarray, seed: int = 0) -> tuple[float, float]:
    from robust_rl.stats import bootstrap_ci

    lo, hi = bootstrap_ci(diff, np.mean, n_boot=2000, seed=seed)
    return float(lo), float(hi)


WEAK_RULES = ("any", "all")


def weak_optimizer_flags(budget: float, result, *, rule: str = "any") -> list[dict[str, Any]]:
    """``weak_optimizers`` at one budget. ``rule="any"`` (the leaderboard's protocols up to 3): a baseline's mean
    is lower than some optimiser's. ``rule="all"`` (protocol 4): the best baseline is significantly lower than
    every optimiser (the paired 95% CI of baseline − optimiser lies below 0 for each), so no optimising attack
    reaches what a non-adaptive one does: the optimisers are broken for this agent."""
    if rule not in WEAK_RULES:
        raise UserError(f"rule must be one of {WEAK_RULES}, got {rule!r}")
    if rule == "all":
        return _broken_optimizers(budget, result)
    means = result.attack_means()
    opt = {n: m for n, m in means.items() if n in OPTIMISERS}
    flags = []
    for base in BASELINES:
        if base not in means or not opt:
            continue
        beaten = sorted(n for n, m in opt.items() if means[base] < m)
        if beaten:
            per = getattr(result, "results", None)  # duck-typed curves without per-attack results: no CI
            sig = [] if per is None else sorted(
                n for n in beaten if _paired_ci(per[base].returns - per[n].returns)[1] < 0)
            flags.append({"flag": "weak_optimizers", "budget": float(budget), "baseline": base, "beaten": beaten,
                          "significant": sig, "beats_all": len(beaten) == len(opt),
                          "baseline_mean": float(means[base]),
                          "message": f"B={budget:g}: {base} ({means[base]:.1f}) beats "
                                     + ", ".join(f"{n} ({opt[n]:.1f}{', CI < 0' if n in sig else ''})"
                                                 for n in beaten)})
    return flags


def _broken_optimizers(budget: float, result) -> list[dict[str, Any]]:
    means = result.attack_means()
    opt = {n: m for n, m in means.items() if n in OPTIMISERS}
    bases = {n: m for n, m in means.items() if n in BASELINES and not math.isnan(m)}  # NaN: ran on no seed
    if hasattr(result, "attack_returns"):  # a curve read back from an entry's per-seed numbers
        per = {n: np.asarray(r, dtype=float) for n, r in result.attack_returns().items()}
    elif getattr(result, "results", None) is not None:  # a WorstCaseResult
        per = {n: np.asarray(r.returns, dtype=float) for n, r in result.results.items()}
    else:
        return []
    if not opt or not bases:
        return []
    base = min(bases, key=lambda n: (bases[n], n))
    highs = {}
    for n in opt:  # on the seeds both ran on (protocol 4's cascade leaves NaN where it skipped one)
        diff = per[base] - per[n]
        diff = diff[~np.isnan(diff)]
        highs[n] = _paired_ci(diff)[1] if diff.size else math.inf
    if not all(h < 0 for h in highs.values()):
        return []
    return [{"flag": "weak_optimizers", "budget": float(budget), "baseline": base, "beaten": sorted(opt),
             "significant": sorted(opt), "beats_all": True, "baseline_mean": float(means[base]),
             "message": f"B={budget:g}: {base} ({means[base]:.1f}) is significantly below every optimising attack ("
                        + ", ".join(f"{n} {opt[n]:.1f}" for n in sorted(opt))
                        + "): the optimisers fail on this agent; raise their effort or check their gradients"}]


def curve_flags(curve: Sequence[tuple[float, Any]], *, env_id: str, tol: float | None = None,
                weak_rule: str = "any") -> list[dict]:
    """Flags of a budget curve ``[(budget, WorstCaseResult), ...]`` (sorted here by budget); ``weak_rule``:
    see ``weak_optimizer_flags``."""
    curve = sorted(((float(b), r) for b, r in curve), key=lambda x: x[0])
    if not curve:
        return []
    flags: list[dict[str, Any]] = []
    for b, res in curve:
        flags += weak_optimizer_flags(b, res, rule=weak_rule)
    means = np.array([r.mean_return for _, r in curve])
    span = float(means.max() - means.min()) if len(means) > 1 else 0.0
    tol = 0.01 * span if tol is None else float(tol)
    for (b0, r0), (b1, r1) in zip(curve, curve[1:]):
        rise = r1.mean_return - r0.mean_return
        if rise > tol:
            paired = r0.seeds == r1.seeds
            lo, hi = _paired_ci(r1.returns - r0.returns) if paired else (float("nan"), float("nan"))
            flags.append({"flag": "non_monotone", "budget": b1, "from_budget": b0, "rise": float(rise),
                          "ci95": [lo, hi], "significant": bool(paired and lo > 0),
                          "message": f"worst case rises from {r0.mean_return:.1f} at B={b0:g} to "
                                     f"{r1.mean_return:.1f} at B={b1:g}"})
    limit = failure_return(env_id)
    b_last, r_last = curve[-1]
    if limit is not None and r_last.mean_return > limit:
        flags.append({"flag": "no_failure", "budget": b_last, "failure_return": limit,
                      "worst": float(r_last.mean_return),
                      "message": f"largest budget B={b_last:g} does not reach failure on {env_id}: worst case "
                                 f"{r_last.mean_return:.1f} > {limit:g}"})
    return flags


def effort_moved(base_mean: float, doubled_mean: float, tolerance: float = EFFORT_TOLERANCE) -> bool:
    return abs(doubled_mean - base_mean) > tolerance * max(abs(base_mean), 1.0)


def effort_flag(victim, env_id: str, threat, budget: float, *, base, adversary=None, episodes: int | None = None,
                seed: int | None = None, factor: int = 2, quick: bool = False, **evaluate_kw) -> dict | None:
    """Re-run the suite at ``budget`` with ``factor``× effort on the seeds of ``base`` (a WorstCaseResult);
    a flag dict if the worst-case mean moves by more than 5% of max(|W|, 1), else None."""
    from robust_rl.eval.suite import build_suite
    from robust_rl.eval.worst_case import evaluate_worst_case

    episodes = int(base.config.get("episodes", len(base.seeds))) if episodes is None else episodes
    seed = int(base.config.get("seed", 0)) if seed is None else seed
    attacks = build_suite(threat, env_id, budget, victim=victim, adversary=adversary, seed=seed, quick=quick,
                          effort=factor, attacks=tuple(n for n in base.names))
    doubled = evaluate_worst_case(victim, env_id, attacks, episodes=episodes, seed=seed, **evaluate_kw)
    if not effort_moved(base.mean_return, doubled.mean_return):
        return None
    return {"flag": "effort_sensitive", "budget": float(budget), "factor": int(factor),
            "worst": float(base.mean_return), "worst_more_effort": float(doubled.mean_return),
            "message": f"B={budget:g}: {factor}x search effort moves the worst case from {base.mean_return:.1f} "
                       f"to {doubled.mean_return:.1f} (> {EFFORT_TOLERANCE:.0%})"}


def format_flags(flags: Sequence[dict]) -> list[str]:
    return [f"[{f['flag']}] {f['message']}" for f in flags]


def flags_from_frame(df, env_id: str) -> list[dict]:
    """Curve flags of a sweep's tidy frame for one agent on ``env_id`` (columns attack, spatial, temporal,
    budget, horizon, seed, return). One curve per (spatial, temporal, H): at each budget B the worst case is
    over the attacks of that budget — LAS (and other windowed attacks) of that temporal norm, and the
    per-step attacks (random, MAS: no temporal norm) of the same spatial norm, H and B, on shared seeds."""
    from robust_rl.eval.result import EvalResult
    from robust_rl.eval.worst_case import WorstCaseResult

    d = df[df["attack"].astype(str) != "none"]
    if d.empty:
        return []
    temporal = d["temporal"].fillna("").astype(str)
    out: list[dict] = []
    for (ps, H), g in d.groupby([d["spatial"].astype(str), d["horizon"]], sort=True):
        t = temporal.loc[g.index]
        for pt in sorted(set(t) - {""}) or [""]:
            sub = g[(t == pt) | (t == "")]
            curve = []
            for B, gb in sub.groupby("budget", sort=True):
                results = {}
                for attack, ga in gb.groupby("attack", sort=False):
                    ga = ga.sort_values("seed")
                    results[str(attack)] = EvalResult(records=[{"seed": int(s), "return": float(r)} for s, r in
                                                               zip(ga["seed"], ga["return"])], config={})
                try:
                    curve.append((float(B), WorstCaseResult(results=results)))
                except UserError:  # attacks on different seeds: no per-seed worst case
                    continue
            for f in curve_flags(curve, env_id=env_id):
                f["curve"] = f"{ps}/{pt or '-'}, H={H}"
                f["message"] = f"({f['curve']}) {f['message']}"
                out.append(f)
    return out
