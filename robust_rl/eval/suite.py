"""The attack suite of a worst case, built from a threat model at one window budget B.

Every attack is held to the threat model's windows (per window of H steps: the ℓ_{p_t} norm of the per-step
ℓ_{p_s} norms ≤ B):

- ``random`` and ``mas`` have a per-step cap only. They get b = ``threat.step_cap(B)``: with the default
  ``step_budget: window`` that is B / H^{1/p_t} (B/√H for ℓ2), the largest constant per-step norm that fits
  every window — the strongest per-step attack inside the threat model (the paper's B/H is smaller for ℓ2;
  ``step_budget: B/H`` selects it, as the attacks/paper-*.yaml files do).
- ``las``: LAS(B, H) with the threat's norms.
- ``universal``: a pattern fitted against ``victim`` by CEM (``fit_universal``) on fit seeds disjoint from the
  evaluation seeds of ``seed``.
- ``plan``: PlanAttack(B, H), its candidates seeded with the fitted universal pattern when there is one. What
  scores a candidate still running at the end of its rollout is ``plan_value``: ``"fit"`` (the default) a value
  function the suite fits itself (``robust_rl.eval.value_fit.fit_value``) on the victim's rollouts under the
  universal pattern at ``PLAN_FIT["scales"]`` × B, on fit seeds disjoint from the evaluation seeds, discounted by
  ``plan_gamma`` (none when the suite has no universal attack), so the numbers depend on the policy's actions
  only; ``"critic"`` the victim's own critic and discount, which reads what a model says about itself (γ, value
  weights, reward scales) and not only what it does (the leaderboard's protocols up to 3). A threat file may not
  set plan's ``value`` under ``"fit"``.
- ``plan_universal``: plan as a rollout step over the fitted universal pattern: PlanAttack(B, H,
  ``tail_policy="universal"``), every candidate deviates in the current window and then follows the pattern for
  ``tail`` steps (default ``PLAN_UNIVERSAL_TAIL`` = 120, long enough to reach the fall; benchmarks/plan_rollout.py),
  with plan's bootstrap (the same fitted value, or the critic under ``plan_value="critic"``). Needs the
  ``universal`` attack in the suite (or ``universal=``). Its result is ``plan_universal``'s name in the worst case.
- ``learned``: LearnedAttack(B, H) from ``adversary`` (a trained adversary's folder or zip), only when given.

Options come from the threat file's ``suite:`` block (only the attacks listed there are built, in the
order random, mas, las, universal, plan, plan_universal, learned), and every attack is built by name through
``robust_rl.attacks.registry.make_attack``. ``quick`` shrinks the searches (universal: population ≤ 8,
iterations ≤ 2, fit_max_steps ≤ 200; plan: iterations 1) for smoke tests. ``effort`` multiplies the search
effort — gradient steps of MAS/LAS, the universal fit's population, plan's candidates — which the
effort flag (``robust_rl.eval.flags.effort_flag``) uses with effort 2.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from robust_rl.attacks.base import Attack, check_budget, check_positive_int
from robust_rl.attacks.registry import REGISTRY, make_attack
from robust_rl.attacks.threat import ThreatModel, load_threat
from robust_rl.errors import UserError

ORDER = ("random", "mas", "las", "universal", "plan", "plan_universal", "learned")
PLAN_UNIVERSAL_TAIL = 120
"""``plan_universal``'s default tail: zoo PPO Walker2d B = 0.25 (5 seeds) 298.5 against the pattern's 332.0; zoo PPO
LunarLander (20 seeds) 49.6-114.8 below the pattern at B = 0.5-2 (results/attacks-*/plan-rollout/)."""
PLAN_VALUES = ("fit", "critic")
PLAN_FIT = {"scales": (0.5, 1.0, 1.5, 2.0), "episodes": 2, "method": "mlp"}
"""The fitted bootstrap's rollouts: ``episodes`` of the victim per scale s under the universal pattern at s × B."""


def _box_scale(env_id: str, spatial: str) -> float:
    import gymnasium as gym

    from robust_rl.attacks.projections import norm_order

    env = gym.make(env_id)
    space = env.action_space
    env.close()
    return float(np.linalg.norm(np.asarray(space.high, np.float64) - space.low, ord=norm_order(spatial)))


def build_suite(threat: ThreatModel | str, env_id: str, budget: float, *, victim, adversary=None, seed: int = 0,
                quick: bool = False, effort: int = 1, attacks: tuple[str, ...] | None = None,
                universal: Attack | None = None, progress: Callable[[str], None] | None = None,
                plan_value: str = "fit", plan_gamma: float = 1.0, fault: str | None = None) -> dict[str, Attack]:
    """name -> Attack for the worst case at window budget ``budget`` (see the module doc).

    ``attacks``: build only these (default: the threat's suite; ``learned`` needs ``adversary``).
    ``seed`` is the evaluation seed: it seeds the attacks and the fit seeds avoid its episode seeds.
    ``universal``: an already fitted UniversalAttack for this victim and budget, reused instead of a new fit
    (and to seed plan's candidates). ``plan_value``, ``plan_gamma``: plan's bootstrap (see the module doc).
    ``fault``: a faults threat's fault (stuck, drop, delay, gain); ``budget`` is then its severity."""
    if plan_value not in PLAN_VALUES:
        raise UserError(f"plan_value must be one of {PLAN_VALUES}, got {plan_value!r}")
    critic = plan_value == "critic"
    if isinstance(threat, str):
        threat = load_threat(threat)
    if getattr(threat, "kind", None):  # PR-MDP, NR-MDP, faults, coupled: their own factory
        return _kind_suite(threat, env_id, budget, victim=victim, adversary=adversary, seed=seed, attacks=attacks,
                           quick=quick, effort=effort, fault=fault)
    if fault is not None:
        raise UserError(f"fault={fault!r} is for a faults threat, but {threat.name!r} is an additive-δ threat; "
                        "drop the fault or use the faults threat")
    B = check_budget(budget)
    effort = check_positive_int(effort, "effort")
    names = [n for n in ORDER if n in (threat.suite or dict.fromkeys(ORDER))]
    if attacks is not None:
        unknown = sorted(set(attacks) - set(ORDER))
        if unknown:
            raise UserError(f"unknown suite attack(s) {unknown}; use {', '.join(ORDER)}")
        names = [n for n in ORDER if n in attacks]
    if adversary is None:
        names = [n for n in names if n != "learned"]
    # every attack gets (B, H, the norms): the registry reads B as the window budget of LAS, plan and learned and
    # derives the per-step cap b of random and MAS from it by the threat's rule (``ThreatModel.step_cap``)
    common: dict[str, Any] = {"budget": B, "horizon": threat.horizon, "spatial": threat.spatial,
                              "temporal": threat.temporal, "step_temporal": threat.step_temporal,
                              "relative": threat.relative, "seed": int(seed)}
    if "plan_universal" in names and universal is None and "universal" not in names:
        raise UserError(f"threat model {threat.name!r}: plan_universal follows the fitted universal pattern after "
                         "each window; list universal in the suite too")
    out: dict[str, Attack] = {}
    value = None  # plan's fitted bootstrap, fitted once for plan and plan_universal
    for name in names:
        if progress is not None:
            progress(name)
        opts = threat.options(name)
        if name in ("random", "mas", "las"):
            if name != "random" and effort > 1:
                opts["steps"] = int(opts.get("steps", 25)) * effort
            out[name] = make_attack(name, **common, **opts)
        elif name == "universal":
            if universal is None:
                universal = _fit(threat, env_id, B, victim, opts, seed=seed, quick=quick, effort=effort)
            out[name] = universal
        elif name in ("plan", "plan_universal"):
            if name == "plan_universal":
                if opts.get("tail_policy", "universal") != "universal":
                    raise UserError(f"threat model {threat.name!r}: plan_universal is plan with "
                                     "tail_policy='universal'; remove its tail_policy option (or use plan)")
                opts["tail_policy"] = "universal"
                opts.setdefault("tail", PLAN_UNIVERSAL_TAIL)
            if quick:
                opts["iterations"] = 1
            if effort > 1:
                opts["candidates"] = int(opts.get("candidates", 8 if name == "plan" else 4)) * effort
            if universal is not None and "universal" not in opts:
                scale = _box_scale(env_id, threat.spatial) if threat.relative else 1.0
                opts["universal"] = universal.pattern * scale
            if critic:  # protocol <= 3: the victim's own critic (what it was then)
                opts.setdefault("value", "critic")
            elif "value" in opts:
                raise UserError(f"threat model {threat.name!r}: {name}'s 'value' option is set by the suite (a value "
                                 "fitted on the victim's rollouts, as the leaderboard's protocol 4 has it); remove it")
            elif universal is not None and opts.get("bootstrap", True):
                if value is None:
                    value = _plan_value(victim, env_id, universal, seed=seed, gamma=plan_gamma)
                opts["value"] = value
            attack = make_attack("plan", **common, **opts)
            if name == "plan_universal":
                attack.name = "plan_universal"  # its results and config carry the suite's name
            out[name] = attack
        elif name == "learned":
            opts = {k: v for k, v in opts.items() if k not in REGISTRY["learned"].fit_options}
            out[name] = make_attack("learned", adversary=adversary, env_id=env_id, **common, **opts)
    if not out:
        raise UserError(f"threat model {threat.name!r} builds no attack here; list attacks in its 'suite:'")
    return out


def _kind_suite(threat, env_id, budget, *, victim, adversary, seed, attacks, quick=False,
                effort=1, fault=None) -> dict[str, Attack]:
    """The suite of a threat of another kind (``robust_rl.attacks.kinds``) at grid value ``budget``: PR-MDP and
    NR-MDP as a leaderboard cell builds it (``build_takeover_suite``: ``quick`` and ``effort`` scale the universal
    ā's search), the others attack by attack (faults: of ``fault``, at severity ``budget``)."""
    from robust_rl.attacks.kinds import SUITES
    from robust_rl.attacks.takeover import TAKEOVERS
    from robust_rl.eval.kind_search import build_kind_attack, build_takeover_suite

    if threat.kind == "faults" and fault is None:
        grid = threat.budgets.get(env_id) or {}
        raise UserError(f"threat model {threat.name!r} (faults) needs a fault besides its severity: --fault NAME "
                        f"(fault=NAME in Python), one of {', '.join(grid) or 'stuck, drop, delay, gain'}")
    if threat.kind != "faults" and fault is not None:
        raise UserError(f"fault={fault!r} is for a faults threat, not {threat.kind!r}; drop it")
    names = [n for n in (attacks or threat.suite or SUITES[threat.kind])]
    if adversary is None:
        names = [n for n in names if n != "learned"] if attacks is None else names
    if threat.kind in TAKEOVERS:
        return build_takeover_suite(threat, env_id, float(budget), victim=victim, adversary=adversary, seed=int(seed),
                                    quick=quick, effort=effort, attacks=names)
    return {n: build_kind_attack(threat, n, budget=float(budget), env_id=env_id, victim=victim, adversary=adversary,
                                 fault=fault, seed=int(seed), eval_seed=int(seed)) for n in names}


def _plan_value(victim, env_id, universal, *, seed, gamma):
    """Plan's fitted bootstrap: V fitted on the victim's rollouts under the universal pattern at several scales."""
    from robust_rl.eval.value_fit import fit_value, scaled_universals

    return fit_value(victim, env_id, attacks=scaled_universals(universal, PLAN_FIT["scales"]),
                     episodes=PLAN_FIT["episodes"], gamma=float(gamma), method=PLAN_FIT["method"],
                     fit_seed=int(seed), eval_seed=int(seed))


def _fit(threat, env_id, B, victim, opts, *, seed, quick, effort):
    from robust_rl.eval.universal_fit import fit_universal

    fit_keys = REGISTRY["universal"].fit_options
    fit = {k: v for k, v in opts.items() if k in fit_keys}
    attack_opts = {k: v for k, v in opts.items() if k not in fit_keys}
    if quick:
        fit["population"] = min(int(fit.get("population", 24)), 8)
        fit["iterations"] = min(int(fit.get("iterations", 4)), 2)
        fit["fit_max_steps"] = min(int(fit.get("fit_max_steps") or 200), 200)
    if effort > 1:
        fit["population"] = int(fit.get("population", 24)) * effort
    return fit_universal(victim, env_id, budget=B, horizon=threat.horizon, spatial=threat.spatial,
                         temporal=threat.temporal, relative=threat.relative, eval_seed=int(seed), seed=int(seed),
                         **fit, **attack_opts)
