"""Fit a universal perturbation against a victim: CEM over directions (and per-step allocations).

The search space is the shape of a periodic pattern of P δ's: P directions in R^d and, for P > 1, P
allocation logits (per-step norms ∝ exp(logit)). Every candidate is normalised by ``UniversalAttack`` so
that its worst window spends exactly B — so every candidate, and the result, fits the windowed threat model
by construction. A candidate's score is its mean return over ``fit_episodes`` training episodes, capped at
``fit_max_steps`` steps each (None, the default: full episodes, like the evaluation; a cap makes the fit
faster but blind to what happens late — e.g. a LunarLander pushed off course loses only when it fails to
land). All candidates of an iteration run as one vectorised batch (population × episodes envs,
in-process, no snapshots). CEM: Gaussian over the (ℓ2-normalised) parameters, refit to the best
``elite_frac`` each iteration; the first iteration also tries ±e_i for a constant δ. The best candidate
ever scored is returned.

Fit seeds come from a stream of their own (``SeedSequence([fit_seed, 0x5EED])``), never from
``episode_seeds``; they are checked to be disjoint from the first 1000 evaluation seeds of ``eval_seed``
(``episode_seeds(eval_seed, n)`` is prefix-stable, so any evaluation of up to 1000 episodes is covered) and
recorded in the attack's ``config()["fit"]``.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from robust_rl.attacks import make_attack
from robust_rl.attacks.base import Attack, check_budget, check_positive_int
from robust_rl.attacks.projections import norm_order
from robust_rl.attacks.universal import UniversalAttack, unit_pattern
from robust_rl.errors import UserError
from robust_rl.eval.episodes import episode_seeds, run_episodes

DISJOINT_CHECK = 1000


def fit_seed_list(fit_seed: int, n: int) -> list[int]:
    """Training episode seeds: a stream separate from ``episode_seeds`` (which uses SeedSequence(seed))."""
    states = np.random.SeedSequence([int(fit_seed), 0x5EED]).generate_state(int(n), dtype=np.uint32)
    return [int(s % (2**31 - 1)) for s in states]


def check_disjoint(fit_seeds, eval_seed: int, n: int = DISJOINT_CHECK) -> None:
    common = sorted(set(int(s) for s in fit_seeds) & set(episode_seeds(int(eval_seed), n)))
    if common:
        raise UserError(f"fit seeds {common[:5]} are also evaluation seeds of seed {eval_seed}; "
                         f"choose other fit seeds (or leave fit_seeds unset)")


class _PopulationAttack(Attack):
    """Row r plays candidate r // per: unit patterns (N, P, d), each scaled by B (fits every window)."""

    name = "universal-population"

    def __init__(self, *, budget, units: np.ndarray, per: int, spatial_p, relative):
        super().__init__(budget=budget, spatial_p=spatial_p, relative=relative, seed=0)
        self.units, self.per = units, int(per)
        self.norms = np.linalg.norm(units, ord=self.spatial_p, axis=-1)  # (N, P)

    def _index(self, rows):
        return rows // self.per, self.t[rows] % self.units.shape[1]

    def _cap(self, rows):
        c, j = self._index(rows)
        return self.budget * self.scale * self.norms[c, j] * (1.0 + 1e-12)

    def _perturb(self, victim, obs, actions, rows, sims):
        c, j = self._index(rows)
        return self.budget * self.scale * self.units[c, j]


def _envs(env_id: str, n: int, env_kwargs: dict | None, victim=None):
    import gymnasium as gym

    make = getattr(victim, "make_gym_env", None)  # the victim's env_kwargs and observation pipeline, if any
    if make is not None:
        return [make(env_id, **(env_kwargs or {})) for _ in range(n)]
    return [gym.make(env_id, **(env_kwargs or {})) for _ in range(n)]  # in-process: the fit needs no snapshots


def _score(victim, env_id, units, fit_seeds, *, budget, spatial_p, relative, max_steps, deterministic,
           env_kwargs) -> np.ndarray:
    """Mean fit return of each candidate (N,): all candidates × fit seeds as one batch."""
    per = len(fit_seeds)
    seeds = [s for _ in range(len(units)) for s in fit_seeds]
    envs = _envs(env_id, len(seeds), env_kwargs, victim)
    try:
        victim.check_env(envs[0], env_id)
        attack = _PopulationAttack(budget=budget, units=units, per=per, spatial_p=spatial_p, relative=relative)
        res = run_episodes(victim, env_id, attack, envs, seeds, seed=0, deterministic=deterministic,
                           max_steps=max_steps)
    finally:
        for env in envs:
            env.close()
    return res.returns.reshape(len(units), per).mean(axis=1)


def _units(theta: np.ndarray, period: int, d: int, horizon: int, ps: float, pt: float) -> np.ndarray:
    """Parameters (N, P*d [+ P]) -> unit patterns (N, P, d) whose worst window norm is 1."""
    dirs = theta[:, :period * d].reshape(-1, period, d)
    norms = np.linalg.norm(dirs, ord=ps, axis=-1, keepdims=True)
    dirs = dirs / np.where(norms > 0, norms, 1.0)
    if period > 1:
        logits = theta[:, period * d:]
        dirs = dirs * np.exp(np.clip(logits - logits.max(-1, keepdims=True), -20, 0))[..., None]
    return np.stack([unit_pattern(u, horizon, ps, pt) for u in dirs])


def fit_universal(victim, env_id: str, *, budget: float, horizon: int = 5, spatial="l2", temporal="l2",
                  relative: bool = False, fit_seeds=None, period: int = 1, population: int = 24,
                  iterations: int = 4, elite_frac: float = 0.25, fit_episodes: int = 2,
                  fit_max_steps: int | None = None, fit_seed: int = 0, eval_seed: int = 0, seed: int = 0,
                  deterministic: bool = True, env_kwargs: dict | None = None, start_step: int = 0,
                  progress: Callable[[int, float], None] | None = None) -> UniversalAttack:
    """CEM fit of a universal pattern (see the module doc); returns a ready ``UniversalAttack``.

    ``seed`` seeds the CEM sampling; ``fit_seed`` the training episode stream; ``eval_seed`` is the
    evaluation seed the fit seeds must avoid. ``progress(iteration, best_return)`` after each iteration."""
    B = check_budget(budget)
    H = check_positive_int(horizon, "horizon")
    P = check_positive_int(period, "period")
    N = check_positive_int(population, "population")
    iters = check_positive_int(iterations, "iterations")
    if fit_max_steps is not None:
        fit_max_steps = check_positive_int(fit_max_steps, "fit_max_steps")
    if not 0.0 < float(elite_frac) <= 1.0:
        raise UserError(f"elite_frac must be in (0, 1], got {elite_frac!r}")
    ps, pt = norm_order(spatial), norm_order(temporal)
    if pt not in (1.0, 2.0):
        raise UserError(f"temporal norm must be l1 or l2, got {temporal!r}")
    if fit_seeds is None:
        fit_seeds = fit_seed_list(fit_seed, check_positive_int(fit_episodes, "fit_episodes"))
    fit_seeds = [int(s) for s in fit_seeds]
    if not fit_seeds:
        raise UserError("fit_seeds is empty; give at least one training episode seed")
    check_disjoint(fit_seeds, eval_seed)
    import gymnasium as gym

    probe = gym.make(env_id, **(env_kwargs or {}))
    d = int(np.prod(probe.action_space.shape))
    probe.close()
    dim = P * d + (P if P > 1 else 0)
    rng = np.random.default_rng(int(seed))
    mean, std = np.zeros(dim), np.ones(dim)
    n_elite = max(1, int(np.ceil(float(elite_frac) * N)))
    best_score, best_unit, history = np.inf, None, []
    t0 = time.perf_counter()
    for it in range(iters):
        theta = mean + std * rng.normal(size=(N, dim))
        if it == 0 and P == 1 and N >= 2 * d + 2:  # the signed axes: engine cuts, single-joint pushes
            theta[:2 * d] = np.concatenate([np.eye(d), -np.eye(d)])
        units = _units(theta, P, d, H, ps, pt)
        if B == 0:
            units = units[:1]
            theta = theta[:1]
        scores = _score(victim, env_id, units, fit_seeds, budget=B, spatial_p=ps, relative=relative,
                        max_steps=fit_max_steps, deterministic=deterministic, env_kwargs=env_kwargs)
        k = int(np.argmin(scores))
        if scores[k] < best_score:
            best_score, best_unit = float(scores[k]), units[k]
        history.append(float(scores.min()))
        if progress is not None:
            progress(it + 1, best_score)
        if B == 0:
            break
        elite = theta[np.argsort(scores, kind="stable")[:n_elite]].copy()
        dirs = elite[:, :P * d].reshape(-1, P, d)
        dirs /= np.maximum(np.linalg.norm(dirs, axis=-1, keepdims=True), 1e-12)  # scale-free directions
        elite[:, :P * d] = dirs.reshape(len(elite), -1)
        mean, std = elite.mean(0), elite.std(0) + 0.05
    fit = {"method": "cem", "fit_seeds": fit_seeds, "fit_seed": int(fit_seed), "eval_seed": int(eval_seed),
           "disjoint_from_first_eval_seeds": DISJOINT_CHECK, "fit_episodes": len(fit_seeds),
           "fit_max_steps": fit_max_steps, "population": N, "iterations": iters, "elite_frac": float(elite_frac),
           "period": P, "cem_seed": int(seed), "best_fit_return": best_score, "history": history,
           "candidates": N * len(history), "wall_s": round(time.perf_counter() - t0, 2)}
    return make_attack("universal", budget=B, horizon=H, spatial=spatial, temporal=temporal, pattern=best_unit,
                       relative=relative, start_step=start_step, seed=seed, fit=fit)
