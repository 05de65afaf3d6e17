"""The bounded score of protocol 4: floored normalised returns, robust success rates, breaking budgets.

Pure functions over arrays; shapes are ``(budgets, seeds)`` with budgets sorted ascending.

- **Floor.** A failure counts as a failure however spectacular: each episode's normalised return
  ``(R - R_low) / (R_ref - R_low)`` is floored at 0 (no cap above), so one catastrophic budget cannot decide
  a ranking by *how* agents fail there.
- **Nested budgets.** A δ sequence that fits budget B fits every larger budget of the same threat model, so a
  seed's worst case at B' ≥ B is at most its worst case at B. ``nested_worst`` enforces this by construction:
  the running minimum over budgets, with the witness (the attack and the budget whose δ sequence reached it).
- **Robust success rate** at each budget: the fraction of seeds whose worst-case return is at least the env's
  failure return (``robust_rl.eval.flags.FAILURE_RETURN``) — RL's analogue of robust accuracy.
- **Breaking budget** of a seed: the smallest budget at which its worst case fails. On the grid it is known to
  lie in a bracket ``(B_k, B_{k+1}]``; ``bisect_breaking_budget`` narrows a bracket to a stated tolerance with
  any "does the worst case fail at B?" oracle. The **robustness radius** is the median breaking budget over
  seeds, with a bootstrap CI.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from robust_rl.errors import UserError

__all__ = ["floored", "nested_worst", "success_rates", "grid_brackets", "bisect_breaking_budget",
           "robustness_radius", "cascade_order", "cascade_mask", "cascade_counts"]


def floored(normalised: Any) -> np.ndarray:
    """Normalised returns floored at 0 (elementwise; no cap above)."""
    a = np.asarray(normalised, dtype=float)
    if not np.all(np.isfinite(a)):
        raise ValueError("normalised returns must be finite to be floored")
    return np.maximum(a, 0.0)


def nested_worst(budgets: Sequence[float], tables: Sequence[dict[str, Sequence[float]]]
                 ) -> tuple[np.ndarray, list[list[dict[str, Any]]]]:
    """The per-seed worst case at each budget with smaller budgets' witnesses carried forward.

    ``tables[k]`` maps attack name → per-seed returns at ``budgets[k]`` (ascending; the same seeds everywhere).
    Returns ``(worst (budgets, seeds), witness[k][i] = {"attack", "budget"})``: ``worst[k, i]`` is the lowest
    return over every attack at every budget ≤ budgets[k]. Ties go to the smaller budget, then to the attack
    listed first, so the witness is the cheapest δ sequence that reaches the value. A return may be None or NaN
    (an attack a cascade skipped on that seed): it never wins, and every seed needs one return per budget."""
    b = [float(x) for x in budgets]
    if len(b) != len(tables) or not b:
        raise ValueError(f"{len(b)} budgets for {len(tables)} tables")
    if any(x >= y for x, y in zip(b, b[1:])):
        raise UserError(f"budgets must be strictly ascending, got {b}")
    n = None
    worst, witness = [], []
    best: np.ndarray | None = None
    best_w: list[dict[str, Any]] = []
    for budget, table in zip(b, tables):
        names = list(table)
        arr = np.array([table[a] for a in names], dtype=float)  # (attacks, seeds); None -> NaN
        if arr.ndim != 2 or not names:
            raise UserError(f"budget {budget:g}: no attack returns")
        if n is None:
            n = arr.shape[1]
        elif arr.shape[1] != n:
            raise ValueError(f"budget {budget:g}: {arr.shape[1]} seeds, expected {n}")
        skipped = np.isnan(arr)
        if skipped.all(axis=0).any():
            raise UserError(f"budget {budget:g}: no attack returned on seed {int(np.argmax(skipped.all(axis=0)))}: "
                             "the first attack of a cascade runs on every seed")
        arr = np.where(skipped, np.inf, arr)
        idx = arr.argmin(axis=0)  # first minimum: ties go to the attack listed first; skipped pairs never win
        here = arr[idx, np.arange(n)]
        if best is None:
            best, best_w = here, [{"attack": names[j], "budget": budget} for j in idx]
        else:
            better = here < best  # strictly lower: ties keep the smaller budget's witness
            best = np.where(better, here, best)
            best_w = [{"attack": names[j], "budget": budget} if better[i] else best_w[i] for i, j in enumerate(idx)]
        worst.append(best.copy())
        witness.append([dict(w) for w in best_w])
    return np.array(worst), witness


def success_rates(worst: Any, failure_return: float) -> np.ndarray:
    """Per budget, the fraction of seeds whose worst-case return is at least ``failure_return``."""
    w = np.asarray(worst, dtype=float)
    if w.ndim != 2:
        raise ValueError(f"worst must be (budgets, seeds), got shape {w.shape}")
    return (w >= float(failure_return)).mean(axis=1)


def grid_brackets(budgets: Sequence[float], worst: Any, failure_return: float) -> list[tuple[float, float]]:
    """Per seed, the bracket ``(lo, hi]`` of its breaking budget read off the grid.

    ``lo`` is the largest grid budget it survives (0.0 if it fails at the smallest) and ``hi`` the smallest at
    which it fails (``inf`` if it survives the whole grid). ``worst`` must be nested (``nested_worst``), so a
    seed that fails once fails at every larger budget."""
    b = np.asarray(budgets, dtype=float)
    fails = np.asarray(worst, dtype=float) < float(failure_return)  # (budgets, seeds)
    if np.any(fails[:-1] & ~fails[1:]):
        raise ValueError("worst is not nested: a seed fails at one budget and survives a larger one "
                         "(compute it with nested_worst)")
    out = []
    for i in range(fails.shape[1]):
        k = int(np.argmax(fails[:, i])) if fails[:, i].any() else len(b)
        out.append((float(b[k - 1]) if k > 0 else 0.0, float(b[k]) if k < len(b) else float("inf")))
    return out


def bisect_breaking_budget(fails_at: Callable[[float], bool], lo: float, hi: float, *, rel_tol: float = 0.1,
                           max_budget: float | None = None, max_calls: int = 12) -> tuple[float, float, int]:
    """Narrow a breaking-budget bracket ``(lo, hi]`` until ``hi - lo <= rel_tol * hi``.

    ``fails_at(B)`` is the oracle (the worst case at B fails); it must be monotone (nested budgets). An upper
    end ``hi = inf`` (the seed survived the whole grid) is first searched by doubling ``lo`` up to
    ``max_budget``; a lower end 0 by halving ``hi`` while it still fails. Returns ``(lo, hi, calls)``: the
    breaking budget lies in ``(lo, hi]``; ``hi`` stays ``inf`` if no budget up to ``max_budget`` breaks it,
    and ``calls`` is how many times the oracle ran (each is one worst-case evaluation of one seed)."""
    if not (0.0 <= lo < hi):
        raise UserError(f"a bracket needs 0 <= lo < hi, got ({lo}, {hi}]")
    calls = 0
    if np.isinf(hi):
        if lo <= 0 or max_budget is None:
            raise UserError("an open bracket (lo, inf] needs lo > 0 and max_budget")
        while np.isinf(hi) and calls < max_calls:
            probe = min(2.0 * lo, float(max_budget))
            calls += 1
            if fails_at(probe):
                hi = probe
            elif probe >= max_budget:
                return probe, float("inf"), calls
            else:
                lo = probe
    if lo == 0.0:
        while calls < max_calls:
            probe = hi / 2.0
            calls += 1
            if fails_at(probe):
                hi = probe
            else:
                lo = probe
                break
    while hi - lo > rel_tol * hi and calls < max_calls:
        mid = 0.5 * (lo + hi)
        calls += 1
        if fails_at(mid):
            hi = mid
        else:
            lo = mid
    return lo, hi, calls


def robustness_radius(brackets: Sequence[tuple[float, float]], *, n_boot: int = 2000, seed: int = 0
                      ) -> dict[str, Any]:
    """The median breaking budget over seeds, with a percentile-bootstrap 95% CI over seeds.

    Each seed's breaking budget is read as its bracket's upper end (the smallest budget known to break it:
    a conservative, i.e. upper, estimate of robustness would be the lower end, and both are reported). A seed
    that survives everything (``inf``) counts as larger than any other; a median that falls on such seeds is
    reported as ``inf`` ("beyond the largest budget tried")."""
    lo = np.array([b[0] for b in brackets], dtype=float)
    hi = np.array([b[1] for b in brackets], dtype=float)
    if not len(hi):
        raise UserError("no seeds")
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(hi), size=(n_boot, len(hi)))
    boot = np.sort(np.median(hi[idx], axis=1))

    def q(p):
        return float(boot[min(int(p * n_boot), n_boot - 1)])

    return {"median": float(np.median(hi)), "median_lower": float(np.median(lo)), "ci95": [q(0.025), q(0.975)],
            "censored": int(np.isinf(hi).sum())}


def cascade_order(costs: dict[str, float]) -> list[str]:
    """Attack names from cheapest to most expensive (ties by name), the order the cascade runs them in."""
    return sorted(costs, key=lambda a: (float(costs[a]), a))


def cascade_mask(table: Any, threshold: float) -> np.ndarray:
    """Which (attack, seed) pairs a cascade runs, given its returns ``table`` (attacks in the order they ran,
    seeds; NaN or None where skipped): attack k runs on seed i exactly when the lowest return of the attacks
    before it that ran on i is above ``threshold`` (the first attack runs on every seed)."""
    a = np.array(table, dtype=float)
    if a.ndim != 2 or not a.shape[0]:
        raise ValueError(f"table must be (attacks, seeds), got shape {a.shape}")
    run = np.ones(a.shape, dtype=bool)
    so_far = np.full(a.shape[1], np.inf)
    for k in range(a.shape[0]):
        run[k] = so_far > float(threshold)
        so_far = np.where(run[k] & ~np.isnan(a[k]), np.minimum(so_far, np.nan_to_num(a[k], nan=np.inf)), so_far)
    return run


def cascade_counts(names: Sequence[str], table: Any) -> dict[str, dict[str, int]]:
    """Per attack ``{"ran": seeds with a return, "won": seeds whose minimum over the attacks it reached}``, from
    ``table`` (attacks in the order of ``names``, seeds; NaN or None where skipped; ties: the attack listed
    first, skipped pairs never win)."""
    a = np.array(table, dtype=float)
    if a.ndim != 2 or a.shape[0] != len(names):
        raise ValueError(f"table must be ({len(names)} attacks, seeds), got shape {a.shape}")
    ran = ~np.isnan(a)
    win = np.where(ran, a, np.inf).argmin(axis=0)
    return {n: {"ran": int(ran[k].sum()), "won": int((win == k).sum())} for k, n in enumerate(names)}
