"""Does a replay of a zoo agent on another platform agree with its stored returns? The agreement rule.

``chaos_probe`` measures on this machine how far rounding alone moves each episode's return
(``jittered_victim`` perturbs the observations by a relative ``JITTER``); ``replay_agreement`` compares a
replay with stored returns seed by seed (on the stable seeds) and in the mean. Cards themselves are made and
checked by ``robust_rl.train.cards``.
"""

from __future__ import annotations

from typing import Any

from robust_rl.errors import UserError

__all__ = ["AGREEMENT", "JITTER", "SENSITIVITY", "chaos_probe", "jittered_victim", "replay_agreement"]


#: Agreement of a replay with a stored result from another platform (``replay_agreement``): a seed agrees when
#: its return is within ``seed_tol`` of the stored one (in units of the env's normalisation range
#: R_ref - R_low), and the replay agrees when at least ``min_fraction`` of its *stable* seeds do and the mean
#: difference is within ``max(seed_tol, 3 standard errors)``. The tolerance lies between the spread that a
#: change of platform causes and the shift that a real bug causes, both measured by
#: ``benchmarks/platform_spread.py`` (its results and the reasoning: docs/reproducibility.md).
AGREEMENT = {"seed_tol": 0.005, "min_fraction": 0.75}
#: The relative perturbation of the observations that ``chaos_probe`` uses to find episodes whose return a
#: rounding difference alone can move (a float32 product rounds at a relative 6e-8; this is a few ulps more).
JITTER = 1e-6
#: ``chaos_probe``'s tolerance, in multiples of the median seed's displacement under the jitter.
SENSITIVITY = 3.0


def chaos_probe(replayed, jittered, unit: float, *, seed_tol: float = AGREEMENT["seed_tol"]) -> dict[str, Any]:
    """How sensitive this agent's episodes are to rounding, measured on this machine.

    ``jittered`` is the same replay with every observation perturbed by a relative ``JITTER``
    (``jittered_victim``). Returns ``{"tolerance": per-seed tolerance in units of ``unit``, "chaotic": mask}``:
    the tolerance is ``max(seed_tol, SENSITIVITY × the median seed's displacement)``, so an agent whose
    returns move with rounding gets a tolerance to match, and a seed that the perturbation moves beyond it is
    *chaotic*: its value on another platform is not evidence either way."""
    import numpy as np

    moved = np.abs(np.asarray(jittered, dtype=float) - np.asarray(replayed, dtype=float)) / float(unit)
    tol = max(float(seed_tol), SENSITIVITY * float(np.median(moved)))
    return {"tolerance": tol, "chaotic": moved > tol}


def jittered_victim(victim):
    """``victim`` whose ``act`` sees every observation scaled by ``1 + JITTER`` (the chaos probe)."""
    import copy

    twin = copy.copy(victim)
    act = victim.act
    twin.act = lambda obs, *a, **k: act(obs * (1.0 + JITTER), *a, **k)
    return twin


def replay_agreement(replayed, stored, unit: float, *, chaotic=None, seed_tol: float = AGREEMENT["seed_tol"],
                     min_fraction: float = AGREEMENT["min_fraction"]) -> dict[str, Any]:
    """Does a replay on another platform agree with a stored result, episode by episode (same seeds)?

    Two checks, both must hold:

    - *seed by seed*, on the stable seeds (those not marked in ``chaotic``, see ``chaos_probe``): at least
      ``min_fraction`` of them within ``seed_tol · unit`` of the stored return (skipped when every seed is
      chaotic);
    - *in the mean*: |mean difference| at most ``max(seed_tol · unit, 3 standard errors)`` of the differences,
      which catches a systematic shift (statistics left out, another policy) even when every seed is chaotic.

    Returns ``{"ok", "within" (fraction of stable seeds within tolerance, or None), "stable" (their count),
    "tolerance" (in return units), "max_abs_diff", "mean_shift" (mean difference / unit), "mean_ok"}``."""
    import numpy as np

    got, ref = np.asarray(replayed, dtype=float), np.asarray(stored, dtype=float)
    if got.shape != ref.shape or got.ndim != 1 or not len(got):
        raise UserError(f"a replay of {got.shape} returns cannot be compared with {ref.shape} stored ones")
    d = got - ref
    tol = float(seed_tol) * float(unit)
    stable = np.ones(len(d), bool) if chaotic is None else ~np.asarray(chaotic, dtype=bool)
    within = float(np.mean(np.abs(d[stable]) <= tol)) if stable.any() else None
    se = float(d.std(ddof=1) / np.sqrt(len(d))) if len(d) > 1 else 0.0
    mean_ok = bool(abs(d.mean()) <= max(tol, 3.0 * se))
    return {"ok": bool((within is None or within >= min_fraction) and mean_ok), "within": within,
            "stable": int(stable.sum()), "tolerance": tol, "max_abs_diff": float(np.abs(d).max()),
            "mean_shift": float(d.mean() / unit), "mean_ok": mean_ok}
