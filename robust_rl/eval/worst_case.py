"""Worst case over an attack suite: every attack on the same episode seeds, the minimum per seed.

For episode seed i and attacks a ∈ A (each run by ``evaluate`` with the same ``seed`` and ``episodes``, so
on the same initial states): W_i = min_a R_i^a, and the attack that reached it wins seed i (ties go to the
attack listed first). The headline is mean_i W_i with a percentile bootstrap CI over seeds — never
min_a mean_i R_i^a, which is larger (ATTACKS.md). JSON keeps ``evaluate``'s schema (``mean_return``,
``episodes``: one record per seed, here with ``winner`` and the return of every attack) plus
``attacks``: each attack's full ``EvalResult``.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from robust_rl.eval.result import EvalResult
from robust_rl.eval.stats import bootstrap_ci


@dataclass
class WorstCaseResult:
    """Per-attack results on shared seeds and their per-seed minimum."""

    results: dict[str, EvalResult]
    config: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        if not self.results:
            raise ValueError("a worst case needs at least one attack result")
        seeds = None
        for name, res in self.results.items():
            s = [r["seed"] for r in res.records]
            if seeds is None:
                seeds = s
            elif s != seeds:
                raise ValueError(f"attack {name!r} ran on other episode seeds than {self.names[0]!r}; "
                                 f"run every attack with the same seed and episodes")
        self.seeds = list(seeds)

    @property
    def names(self) -> list[str]:
        return list(self.results)

    @property
    def matrix(self) -> np.ndarray:
        """Returns, (attacks, seeds), in the order of ``names``."""
        return np.stack([res.returns for res in self.results.values()])

    @property
    def returns(self) -> np.ndarray:
        """W_i: the per-seed minimum over attacks."""
        return self.matrix.min(axis=0)

    @property
    def winners(self) -> list[str]:
        names = self.names
        return [names[i] for i in self.matrix.argmin(axis=0)]  # argmin: the first of tied attacks

    @property
    def mean_return(self) -> float:
        return float(self.returns.mean())

    @property
    def median_return(self) -> float:
        return float(np.median(self.returns))

    def ci95(self, *, n_boot: int = 2000, seed: int = 0) -> tuple[float, float]:
        lo, hi = bootstrap_ci(self.returns, np.mean, n_boot=n_boot, seed=seed)
        return float(lo), float(hi)

    def wins(self) -> dict[str, int]:
        w = self.winners
        return {name: w.count(name) for name in self.names}

    def attack_means(self) -> dict[str, float]:
        return {name: res.mean_return for name, res in self.results.items()}

    @property
    def records(self) -> list[dict[str, Any]]:
        mat, names, winners, worst = self.matrix, self.names, self.winners, self.returns
        return [{"episode": i, "seed": self.seeds[i], "return": float(worst[i]), "winner": winners[i],
                 "returns": {n: float(mat[k, i]) for k, n in enumerate(names)}} for i in range(len(self.seeds))]

    def to_dict(self) -> dict[str, Any]:
        lo, hi = self.ci95()
        return {"mean_return": self.mean_return, "median_return": self.median_return,
                "std_return": float(self.returns.std()), "ci95": [lo, hi], "episodes": self.records,
                "wins": self.wins(), "attack_means": self.attack_means(),
                "attacks": {n: r.to_dict() for n, r in self.results.items()}, "config": self.config}

    def to_json(self, path: str | os.PathLike) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(self.to_dict(), indent=1, default=float))
        os.replace(tmp, path)
        return path

    def summary(self) -> dict[str, Any]:
        lo, hi = self.ci95()
        return {"mean": self.mean_return, "ci_low": lo, "ci_high": hi, "median": self.median_return,
                "wins": self.wins(), "attack_means": self.attack_means()}


def evaluate_worst_case(victim, env_id: str, attacks: Mapping[str, Any], *, episodes: int = 10, seed: int = 0,
                        progress: Callable[[str, int, int], None] | None = None,
                        **evaluate_kw) -> WorstCaseResult:
    """Run every attack of ``attacks`` (name -> Attack, or None for nominal) on the same ``episodes`` seeds
    and return their per-seed worst case. ``evaluate_kw`` go to ``evaluate`` (deterministic, max_steps, ...).
    ``progress``: optional callback ``f(attack_name, done_attacks, n_attacks)``."""
    from robust_rl.eval.evaluate import evaluate

    if not attacks:
        raise ValueError("evaluate_worst_case needs at least one attack (e.g. from build_suite)")
    results: dict[str, EvalResult] = {}
    for k, (name, attack) in enumerate(attacks.items()):
        results[str(name)] = evaluate(victim, env_id, attack, episodes=episodes, seed=seed, **evaluate_kw)
        if progress is not None:
            progress(str(name), k + 1, len(attacks))
    first = next(iter(results.values())).config
    config = {"env_id": env_id, "agent": first.get("agent"), "algo": first.get("algo"), "episodes": episodes,
              "seed": seed, "attacks": {n: r.config.get("attack", {}) for n, r in results.items()},
              "wall_s": round(sum(r.config.get("wall_s", 0.0) for r in results.values()), 3)}
    return WorstCaseResult(results=results, config=config)
