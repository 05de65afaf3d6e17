"""Worst case over an attack suite: every attack on the same episode seeds, the minimum per seed.

For episode seed i and attacks a ∈ A (each run by ``evaluate`` with the same ``seed`` and ``episodes``, so
on the same initial states): W_i = min_a R_i^a, and the attack that reached it wins seed i (ties go to the
attack listed first). The headline is mean_i W_i with a percentile bootstrap CI over seeds — never
min_a mean_i R_i^a, which is larger (docs/attacks.md). JSON keeps ``evaluate``'s schema (``mean_return``,
``episodes``: one record per seed, here with ``winner`` and the return of every attack) plus
``attacks``: each attack's full ``EvalResult``.

**Independent episodes** (``independent=True``). ``evaluate`` steps its episodes as one batch, and an attack's
generator (``Attack.rng``, seeded once) is drawn for every live row of each step, so an episode's δ depends on
which other episodes share the batch and on when they end (and the victim's forward pass is batched). Run
independently, every episode is its own ``evaluate`` run of one env on its own seed, with the attack's generator
re-seeded at its start from ``(attack seed, episode seed)`` (``episode_rng``): its result is a function of its
seed alone, bit for bit the same whichever other episodes run. The numbers are not those of the batched run
(other draws); the cascade needs them.

**Cascade** (``cascade_below=R``, in the manner of AutoAttack; needs ``independent``). The attacks run in the
order given (the suite's, cheapest first), and each runs only on the seeds whose worst case so far is still
above R: a seed at or below R is skipped by every later attack. Its (attack, seed) pairs are ``None`` (NaN in
``matrix``), and the per-seed minimum and winners are taken over the attacks that ran. With R the env's
normalisation low constant R_low, a skipped seed's normalised return is already ≤ 0, so the floored score
(``robust_rl.leaderboard.score.floored``) cannot fall further; every seed that runs gets the same result as
without the cascade (independent episodes), so the floored per-seed worst case, and every number computed from
it, is exactly the full suite's. Unfloored numbers (the worst-case mean, each attack's mean, now over the seeds
it ran on) are not: a skipped seed keeps the value the cheaper attack reached. ``cascade()`` says per attack how
many seeds it ran on and how many it won.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from robust_rl.errors import UserError
from robust_rl.eval.result import EvalResult, ReturnSummary
from robust_rl.io import atomic_write
from robust_rl.stats import bootstrap_ci


@dataclass
class WorstCaseResult(ReturnSummary):
    """Per-attack results on shared seeds and their per-seed minimum.

    ``seeds``: the episode seeds of the worst case. Default: every attack's own (they must all be equal). Given,
    an attack may have run on a subsequence of them (a cascade); the seeds it skipped are ``None`` in its row of
    ``records`` and NaN in ``matrix``. Every seed needs at least one attack's result."""

    results: dict[str, EvalResult]
    config: dict[str, Any] = field(default_factory=dict)
    seeds: list[int] | None = None

    def __post_init__(self):
        if not self.results:
            raise UserError("a worst case needs at least one attack result")
        names = list(self.results)
        if self.seeds is None:
            seeds = None
            for name, res in self.results.items():
                s = [r["seed"] for r in res.records]
                if seeds is None:
                    seeds = s
                elif s != seeds:
                    raise UserError(f"attack {name!r} ran on other episode seeds than {names[0]!r}; "
                                     f"run every attack with the same seed and episodes")
            self.seeds = list(seeds)
        else:
            self.seeds = [int(s) for s in self.seeds]
            if len(set(self.seeds)) != len(self.seeds):
                raise UserError(f"the worst case's seeds {self.seeds} repeat a seed; give each episode seed once")
        col = {s: i for i, s in enumerate(self.seeds)}
        mat = np.full((len(names), len(self.seeds)), np.nan)
        for k, (name, res) in enumerate(self.results.items()):
            idx = [col.get(r["seed"]) for r in res.records]
            if None in idx or idx != sorted(idx) or len(set(idx)) != len(idx):
                raise UserError(f"attack {name!r} ran on seeds {[r['seed'] for r in res.records]}, not a "
                                 f"subsequence of the worst case's seeds {self.seeds}; run it on those seeds")
            mat[k, idx] = res.returns
        bare = np.nonzero(np.isnan(mat).all(axis=0))[0]
        if bare.size:
            raise UserError(f"no attack ran on seed(s) {[self.seeds[i] for i in bare]}; every seed of a worst "
                             "case needs at least one attack's return (the first attack of a cascade runs on all)")
        self._matrix = mat

    @property
    def names(self) -> list[str]:
        return list(self.results)

    @property
    def matrix(self) -> np.ndarray:
        """Returns, (attacks, seeds), in the order of ``names``; NaN where an attack skipped a seed."""
        return self._matrix.copy()

    @property
    def ran(self) -> np.ndarray:
        """(attacks, seeds): whether the attack ran on the seed."""
        return ~np.isnan(self._matrix)

    @property
    def returns(self) -> np.ndarray:
        """W_i: the per-seed minimum over the attacks that ran on seed i."""
        return np.nanmin(self._matrix, axis=0)

    @property
    def winners(self) -> list[str]:
        names = self.names
        # nanargmin: the first of tied attacks, skipped (NaN) pairs never win
        return [names[i] for i in np.nanargmin(self._matrix, axis=0)]

    def ci95(self, *, n_boot: int = 2000, seed: int = 0) -> tuple[float, float]:
        lo, hi = bootstrap_ci(self.returns, np.mean, n_boot=n_boot, seed=seed)
        return float(lo), float(hi)

    def wins(self) -> dict[str, int]:
        w = self.winners
        return {name: w.count(name) for name in self.names}

    def cascade(self) -> dict[str, dict[str, int]]:
        """Per attack, ``{"ran": seeds it ran on, "won": seeds whose worst case it reached}`` (ties: the attack
        listed first)."""
        ran, wins = self.ran.sum(axis=1), self.wins()
        return {n: {"ran": int(ran[k]), "won": int(wins[n])} for k, n in enumerate(self.names)}

    def attack_means(self) -> dict[str, float | None]:
        """Each attack's mean return over the seeds it ran on (all of them without a cascade; None: none)."""
        return {name: res.mean_return if res.records else None for name, res in self.results.items()}

    @property
    def records(self) -> list[dict[str, Any]]:
        mat, names, winners, worst = self._matrix, self.names, self.winners, self.returns
        return [{"episode": i, "seed": self.seeds[i], "return": float(worst[i]), "winner": winners[i],
                 "returns": {n: None if math.isnan(mat[k, i]) else float(mat[k, i]) for k, n in enumerate(names)}}
                for i in range(len(self.seeds))]

    def to_dict(self) -> dict[str, Any]:
        lo, hi = self.ci95()
        out = {"mean_return": self.mean_return, "median_return": self.median_return,
               "std_return": float(self.returns.std()), "ci95": [lo, hi], "episodes": self.records,
               "wins": self.wins(), "attack_means": self.attack_means(),
               "attacks": {n: r.to_dict() if r.records else {"mean_return": None, "median_return": None,
                                                               "std_return": None, "episodes": [],
                                                               "config": r.config}
                           for n, r in self.results.items()}, "config": self.config}
        if not self.ran.all():
            out["cascade"] = self.cascade()
        return out

    def to_json(self, path: str | os.PathLike) -> Path:
        return atomic_write(path, json.dumps(self.to_dict(), indent=1, default=float), mkdir=True)

    def summary(self) -> dict[str, Any]:
        lo, hi = self.ci95()
        return {"mean": self.mean_return, "ci_low": lo, "ci_high": hi, "median": self.median_return,
                "wins": self.wins(), "attack_means": self.attack_means()}


def episode_rng(attack_seed: int | None, episode_seed: int) -> np.random.Generator:
    """The attack's generator for one independent episode: ``default_rng(SeedSequence([attack seed, episode
    seed]))`` (an attack seed None reads as 0, as ``Attack`` reads it)."""
    return np.random.default_rng(np.random.SeedSequence([0 if attack_seed is None else int(attack_seed),
                                                         int(episode_seed)]))


def _check_threshold(cascade_below: Any) -> float | None:
    if cascade_below is None:
        return None
    if isinstance(cascade_below, bool) or not isinstance(cascade_below, (int, float, np.integer, np.floating)) \
            or not math.isfinite(float(cascade_below)):
        raise UserError(f"cascade_below must be a finite return (e.g. the env's R_low), got {cascade_below!r}")
    return float(cascade_below)


def run_independent(victim, env_id: str, attack, seeds: Sequence[int], *, deterministic: bool = True,
                    max_steps: int | None = None, snapshot: str = "auto", env_kwargs: dict | None = None,
                    agent_name: str | None = None) -> EvalResult:
    """``attack`` (None = nominal) on each episode seed of ``seeds`` alone: one env, its own ``evaluate`` loop, the
    attack's generator re-seeded from ``(attack.seed, episode seed)`` at its start (``episode_rng``). Each
    episode's record is a function of its seed only; ``episode`` numbers the records in the order of ``seeds``."""
    import time

    from robust_rl.eval.evaluate import _make_envs, _run

    seeds = [int(s) for s in seeds]
    records, wall, steps, virtual = [], 0.0, 0, 0
    config: dict[str, Any] = {}
    for i, s in enumerate(seeds):
        if attack is not None:
            attack.rng = episode_rng(getattr(attack, "seed", None), s)
        envs = _make_envs(env_id, 1, snapshot, env_kwargs, victim)
        try:
            if i == 0:
                victim.check_env(envs[0], env_id)
            t0 = time.perf_counter()
            v0 = int(getattr(attack, "virtual_steps", 0))
            res = _run(victim, env_id, attack, envs, [s], seed=s, deterministic=deterministic, max_steps=max_steps,
                       trace=False, progress=False, agent_name=agent_name)
            wall += time.perf_counter() - t0
        finally:
            for env in envs:
                env.close()
        records.append({**res.records[0], "episode": i})
        config = res.config
        steps += int(res.config.get("env_steps", 0))
        virtual += int(getattr(attack, "virtual_steps", 0)) - v0
    if not seeds:  # a cascade attack left with no seed to run
        config = {"env_id": env_id, "agent": agent_name or getattr(victim, "name", "agent"),
                  "algo": getattr(victim, "algo", None), "deterministic": deterministic, "max_steps": max_steps,
                  "attack": attack.config() if attack is not None else {"attack": "none"}}
    config = {**config, "episodes": len(seeds), "seed": None, "n_envs": 1, "independent": True,
              "wall_s": round(wall, 3), "env_steps": steps, "virtual_steps": virtual}
    return EvalResult(records=records, config=config)


def evaluate_worst_case(victim, env_id: str, attacks: Mapping[str, Any], *, episodes: int = 10, seed: int = 0,
                        progress: Callable[[str, int, int], None] | None = None, independent: bool = False,
                        cascade_below: float | None = None, **evaluate_kw) -> WorstCaseResult:
    """Run every attack of ``attacks`` (name -> Attack, or None for nominal) on the same ``episodes`` seeds
    (``episode_seeds(seed, episodes)``) and return their per-seed worst case. ``evaluate_kw`` go to ``evaluate``
    (deterministic, max_steps, ...). ``progress``: optional callback ``f(attack_name, done_attacks, n_attacks)``.

    ``independent``: each episode alone, the attack re-seeded per episode (module doc). ``cascade_below``: the
    cascade's threshold R (module doc; needs ``independent``): in the order of ``attacks``, each attack runs only
    on the seeds whose worst case so far is above R."""
    from robust_rl.eval.evaluate import episode_seeds, evaluate

    if not attacks:
        raise UserError("evaluate_worst_case needs at least one attack (e.g. from build_suite)")
    threshold = _check_threshold(cascade_below)
    if threshold is not None and not independent:
        raise UserError("a cascade runs attacks on subsets of the seeds, which changes a batched run's draws for "
                         "the others; pass independent=True with cascade_below")
    if independent:
        unknown = sorted(set(evaluate_kw) - {"deterministic", "max_steps", "snapshot", "env_kwargs", "agent_name"})
        if unknown:
            raise UserError(f"independent episodes take deterministic, max_steps, snapshot, env_kwargs and "
                             f"agent_name, not {unknown}")
    if isinstance(episodes, bool) or not isinstance(episodes, (int, np.integer)) or episodes < 1:
        raise UserError(f"episodes must be an integer >= 1, got {episodes!r}")
    seeds = episode_seeds(seed, episodes)
    worst = np.full(len(seeds), np.inf)
    results: dict[str, EvalResult] = {}
    for k, (name, attack) in enumerate(attacks.items()):
        if not independent:
            res = evaluate(victim, env_id, attack, episodes=episodes, seed=seed, **evaluate_kw)
        else:
            run = [i for i in range(len(seeds)) if threshold is None or worst[i] > threshold]
            res = run_independent(victim, env_id, attack, [seeds[i] for i in run], **evaluate_kw)
            for i, r in zip(run, res.records):
                r["episode"] = i
                worst[i] = min(worst[i], float(r["return"]))
            res.config["seed"] = seed
        results[str(name)] = res
        if progress is not None:
            progress(str(name), k + 1, len(attacks))
    first = next(iter(results.values())).config
    config = {"env_id": env_id, "agent": first.get("agent"), "algo": first.get("algo"), "episodes": episodes,
              "seed": seed, "attacks": {n: r.config.get("attack", {}) for n, r in results.items()},
              "wall_s": round(sum(r.config.get("wall_s", 0.0) for r in results.values()), 3)}
    if independent:
        config["independent"] = True
    if threshold is not None:
        config["cascade_below"] = threshold
    return WorstCaseResult(results=results, config=config, seeds=seeds)
