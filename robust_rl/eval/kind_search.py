"""Fitted attacks of the other threat kinds, and their factory: the searches evaluate the victim, so they live here.

- ``search_fixed_adversary``: the universal ā of PR-MDP / NR-MDP, the constant ā of
  ``robust_rl.attacks.takeover.fixed_candidates`` that minimises the victim's mean return at α;
- ``search_faults``: the universal fault, the fixed (actuator set, onset) of a severity that minimises it;
- ``build_kind_attack``: a threat file's suite attack at one grid value (``robust_rl.attacks.kinds``), with
  the fits above and the coupled universal δ (``robust_rl.eval.universal_fit.fit_universal``);
- ``build_takeover_suite``: a PR-MDP / NR-MDP suite at one α, as the leaderboard's kind-track cells run it.

Both searches score every candidate with ``evaluate`` on fit episodes (``fit_seed``) that must differ from the
evaluation's (``eval_seed``, checked), optionally on a seeded subsample of ``candidates``; ties go to the first
candidate in grid order, and the attack returned carries the search record in ``fit``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from robust_rl.attacks import make_attack
from robust_rl.attacks.base import Attack, check_positive_int
from robust_rl.attacks.coupled import CoupledAttack
from robust_rl.attacks.faults import FAULTS, FaultAttack, fault_grid
from robust_rl.attacks.kinds import SUITES, WHY_NOT, KindThreat
from robust_rl.attacks.takeover import TAKEOVERS, PolicyAdversary, fixed_candidates
from robust_rl.errors import UserError
from robust_rl.eval.evaluate import episode_seeds, evaluate
from robust_rl.eval.universal_fit import check_disjoint, fit_universal

__all__ = ["QUICK_FIT_STEPS", "action_space", "build_kind_attack", "build_takeover_suite", "grid_search",
           "search_faults", "search_fixed_adversary"]

QUICK_FIT_STEPS = 200
"""``build_takeover_suite(quick=True)``: the universal search scores each candidate ā on at most this many steps."""

def action_space(victim, env_id: str, env_kwargs: dict | None = None):
    """The victim's action space, or the env's when the victim does not carry one."""
    space = getattr(victim, "action_space", None)
    if space is None:
        import gymnasium as gym

        probe = gym.make(env_id, **(env_kwargs or {}))
        space = probe.action_space
        probe.close()
    return space


def grid_search(victim, env_id: str, grid: Sequence, make: Callable[[Any], Attack], describe: Callable[[Any], dict],
                *, fit_episodes: int = 2, fit_seed: int = 1, eval_seed: int = 0, candidates: int | None = None,
                seed: int = 0, fit_max_steps: int | None = None, deterministic: bool = True,
                n_envs: int | None = None, env_kwargs: dict | None = None, snapshot: str = "auto") -> Attack:
    """The attack ``make(g)`` of the grid point ``g`` that minimises the victim's mean return (module doc)."""
    fit_episodes = check_positive_int(fit_episodes, "fit_episodes")
    try:
        check_disjoint(episode_seeds(int(fit_seed), fit_episodes), int(eval_seed))
    except UserError as exc:
        raise UserError(f"{exc} (pass another fit_seed)") from None
    grid = list(grid)
    if candidates is not None and check_positive_int(candidates, "candidates") < len(grid):
        keep = np.sort(np.random.default_rng(int(seed)).choice(len(grid), int(candidates), replace=False))
        grid = [grid[i] for i in keep]
    scores = []
    for point in grid:
        res = evaluate(victim, env_id, make(point), episodes=fit_episodes, seed=int(fit_seed),
                       deterministic=deterministic, n_envs=n_envs, max_steps=fit_max_steps, env_kwargs=env_kwargs,
                       snapshot=snapshot)
        scores.append(float(np.mean(res.returns)))
    best = int(np.argmin(scores))
    attack = make(grid[best])
    attack.fit = {"method": "grid", "fit_seed": int(fit_seed), "eval_seed": int(eval_seed),
                  "fit_episodes": fit_episodes, "fit_max_steps": fit_max_steps, "seed": int(seed),
                  "grid": [{**describe(p), "fit_return": s} for p, s in zip(grid, scores)],
                  "best_fit_return": scores[best]}
    return attack


def search_fixed_adversary(victim, env_id: str, *, kind: str, alpha: float, seed: int = 0,
                           env_kwargs: dict | None = None, **search) -> Attack:
    """The universal ā of ``kind`` ("pr-mdp" or "nr-mdp") at α (module doc); ``search``: ``grid_search``'s
    options (fit_episodes, fit_seed, eval_seed, candidates, fit_max_steps, deterministic, n_envs, snapshot)."""
    if kind not in TAKEOVERS:
        raise UserError(f"kind must be pr-mdp or nr-mdp, got {kind!r}")
    space = action_space(victim, env_id, env_kwargs)
    grid = list(fixed_candidates(space.low, space.high))
    return grid_search(victim, env_id, grid, lambda abar: TAKEOVERS[kind](alpha=alpha, adversary=abar, seed=seed),
                       lambda abar: {"abar": np.asarray(abar).tolist()}, seed=seed, env_kwargs=env_kwargs, **search)


def search_faults(victim, env_id: str, *, fault: str, budget: float, onsets=(0,), actuator_sets=None,
                  noop: Any = None, seed: int = 0, env_kwargs: dict | None = None, **search) -> FaultAttack:
    """The universal fault of severity ``budget`` over actuator sets × ``onsets`` (module doc);
    ``search``: ``grid_search``'s options."""
    if fault not in FAULTS:
        raise UserError(f"unknown fault {fault!r}; use one of {', '.join(FAULTS)}")
    d = int(np.prod(action_space(victim, env_id, env_kwargs).shape))
    grid = fault_grid(fault, budget, d, onsets, actuator_sets)
    return grid_search(victim, env_id, grid,
                       lambda g: FaultAttack.from_budget(fault=fault, budget=budget, actuators=list(g[0]), onset=g[1],
                                                         noop=noop),
                       lambda g: {"actuators": list(g[0]), "onset": g[1]}, seed=seed, env_kwargs=env_kwargs, **search)


def _learned_fault(adversary, *, fault: str, budget: float, env_id: str, noop, seed: int):
    """The faults kind's learned attack: ``TriggeredFault`` with the trigger of the folder ``adversary``
    (``robust_rl.train.fault_adversary``; the fault, severity and actuators it was trained for)."""
    from robust_rl.attacks.fault_learned import TriggeredFault, load_fault_trigger

    if adversary is None or not isinstance(adversary, str | Path):
        raise UserError("faults learned needs adversary=<folder> written by "
                        "robust_rl.train.fault_adversary.train_fault_adversary (the trained onset trigger)")
    trigger = load_fault_trigger(adversary, fault=fault, budget=budget, env_id=env_id)
    acts = trigger.card["fault"]["actuators"]
    attack = TriggeredFault.from_budget(fault=fault, budget=budget, actuators=list(acts), noop=noop, seed=seed)
    attack.trigger, attack.latest = trigger, trigger.card["fault"].get("latest")
    return attack


def _need(victim, attack: str, kind: str) -> None:
    if victim is None:
        raise UserError(f"{kind} {attack} fits against the victim; pass victim=...")


def build_kind_attack(threat: KindThreat, attack: str, *, budget: float, env_id: str, victim=None,
                      fault: str | None = None, adversary=None, seed: int = 0, eval_seed: int = 0, **overrides):
    """The suite's ``attack`` of ``threat`` at grid value ``budget`` on ``env_id``.

    ``fault``: which fault (faults files); ``victim``: needed by the fits (universal) and by MAS;
    ``adversary``: pr/nr ``learned``: the ā adversary's folder (``robust_rl.train.takeover_adversary``; read by
    ``robust_rl.attacks.takeover_learned``, played at α = ``budget``) or a callable (see ``PolicyAdversary``);
    coupled ``learned``: the δ adversary's folder; ``overrides`` replace the suite's options. An attack that does
    not apply to the kind is a one-line ``UserError`` naming the ones that do."""
    key = str(attack).lower()
    if key not in SUITES[threat.kind]:
        raise UserError(f"{key!r} does not apply to {threat.kind} ({WHY_NOT[threat.kind]}); use "
                        f"{', '.join(SUITES[threat.kind])}")
    opts = {**threat.suite.get(key, {}), **overrides}
    if threat.kind in TAKEOVERS:
        cls = TAKEOVERS[threat.kind]
        if key == "random":
            return cls(alpha=budget, adversary="uniform", seed=seed)
        if key == "universal":
            _need(victim, key, threat.kind)
            return search_fixed_adversary(victim, env_id, kind=threat.kind, alpha=budget, seed=seed,
                                          eval_seed=eval_seed, **opts)
        if key == "plan":  # one step of lookahead over the universal ā, which it fits first (takeover_plan)
            from robust_rl.attacks.takeover_plan import PLAN_TAKEOVERS

            _need(victim, key, threat.kind)
            base = search_fixed_adversary(victim, env_id, kind=threat.kind, alpha=budget, seed=seed,
                                          eval_seed=eval_seed, **threat.suite.get("universal", {}))
            universal = np.asarray(base.adversary.pattern, dtype=np.float64)[0]
            return PLAN_TAKEOVERS[threat.kind](alpha=budget, seed=seed, universal=universal, **opts)
        if adversary is None:
            raise UserError(f"{threat.kind} learned needs an adversary: the folder the ā trainer wrote "
                            "(robust_rl.train.takeover_adversary) or a callable(obs, actions) -> ā")
        if isinstance(adversary, str | Path):  # a trained folder, read without unpickling
            from robust_rl.attacks.takeover_learned import load_takeover_adversary

            if opts.get("units", "unit") != "unit":
                raise UserError(f"a trained ā folder outputs u in [-1, 1] (units: unit), but the suite's learned "
                                f"says units: {opts['units']}; set learned: {{units: unit}} in the threat file")
            policy = load_takeover_adversary(adversary, alpha=budget, kind=threat.kind, env_id=env_id)
            return cls(alpha=budget, adversary=PolicyAdversary(policy, units="unit"), seed=seed)
        return cls(alpha=budget, adversary=PolicyAdversary(adversary, units=opts.get("units", "env")), seed=seed)
    if threat.kind == "faults":
        if fault is None:
            raise UserError(f"a faults threat needs fault=... (one of {', '.join(FAULTS)})")
        threat.budgets_for(env_id, fault)  # the file covers this fault on this env
        onsets = opts.pop("onsets", threat.param("onsets", default=(0,)))
        noop = (threat.params.get("noop") or {}).get(env_id)
        if key == "universal":
            _need(victim, key, threat.kind)
            return search_faults(victim, env_id, fault=fault, budget=budget, onsets=list(onsets), noop=noop,
                                 seed=seed, eval_seed=eval_seed, **opts)
        if key == "learned":
            return _learned_fault(adversary, fault=fault, budget=budget, env_id=env_id, noop=noop, seed=seed)
        d = int(np.prod(action_space(victim, env_id).shape))
        grid = fault_grid(fault, budget, d, list(onsets))
        acts, onset = grid[int(np.random.default_rng(seed).integers(len(grid)))]  # a random fault, seeded
        return FaultAttack.from_budget(fault=fault, budget=budget, actuators=list(acts), onset=onset, noop=noop,
                                       seed=seed)
    spatial, relative = threat.param("spatial"), threat.param("relative")
    b = threat.param("step_bound", env_id)
    if key == "universal":
        _need(victim, key, threat.kind)
        inner = fit_universal(victim, env_id, budget=b, horizon=1, spatial=spatial, temporal="l2", relative=relative,
                              seed=seed, eval_seed=eval_seed, **opts)
    elif key == "learned":
        if adversary is None:
            raise UserError("coupled learned needs an adversary folder (trained per step, budget b)")
        inner = make_attack("learned", budget=b, horizon=1, spatial=spatial, adversary=adversary, per_step=True,
                            relative=relative, env_id=env_id, seed=seed, **opts)
    elif key == "plan":
        from robust_rl.attacks.coupled_plan import coupled_plan

        return coupled_plan(coupling=budget, step_bound=b, spatial_p=spatial, relative=relative,
                            initial=threat.param("initial"), seed=seed, **opts)
    else:
        inner = make_attack(key, budget=b, spatial=spatial, relative=relative, seed=seed, **opts)
    return CoupledAttack(attack=inner, budget=budget, step_bound=b, spatial_p=spatial, relative=relative,
                         initial=threat.param("initial"), seed=seed)


def build_takeover_suite(threat: KindThreat, env_id: str, alpha: float, *, victim, adversary=None, seed: int = 0,
                         quick: bool = False, effort: int = 1,
                         attacks: Sequence[str] | None = None) -> dict[str, Attack]:
    """name -> Attack of a PR-MDP / NR-MDP threat's suite at ``alpha`` (default: every attack it lists), as a
    leaderboard cell runs it. The one search of the suite is the universal ā's: ``quick`` scores its candidates on
    at most ``QUICK_FIT_STEPS`` steps, ``effort`` multiplies its fit episodes (random draws ā, and the learned
    adversary is trained once, before the cells: neither has a search to scale)."""
    if threat.kind not in TAKEOVERS:
        raise UserError(f"build_takeover_suite runs {' and '.join(TAKEOVERS)} threats, not {threat.kind!r}")
    effort = check_positive_int(effort, "effort")
    out: dict[str, Attack] = {}
    for name in (list(attacks) if attacks is not None else list(threat.suite)):
        over: dict[str, Any] = {}
        if name == "universal":
            opts = threat.suite.get("universal", {})
            if quick:
                over["fit_max_steps"] = min(int(opts.get("fit_max_steps") or QUICK_FIT_STEPS), QUICK_FIT_STEPS)
            if effort > 1:
                over["fit_episodes"] = int(opts.get("fit_episodes", 2)) * effort
        out[name] = build_kind_attack(threat, name, budget=float(alpha), env_id=env_id, victim=victim,
                                      adversary=adversary, seed=int(seed), eval_seed=int(seed), **over)
    return out
