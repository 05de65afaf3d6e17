"""The leaderboard protocol (``PROTOCOL_VERSION``, history beside it): what one entry measures, and how.

A *track* is an env × a threat model (``attacks/<name>.yaml``), named ``<env>__<threat name>``. For one agent:

- **clean**: the agent unattacked on ``CLEAN_EPISODES`` (50) fixed episode seeds, ``episode_seeds(SEED, 50)``;
- **at every budget B of the threat model's grid for the env**: every attack of its suite on the same
  ``ATTACK_EPISODES`` (20) seeds, the first 20 of the clean ones (``episode_seeds`` is prefix-stable), and
  the per-seed worst case ``W_i = min_a R_i^a`` with the attack that reached it. The learned adversary is
  trained against *this* agent (budget-conditioned, once per entry, on training seeds disjoint from these);
- **normalised return** ``(R - R_low) / (R_ref - R_low)`` with the fixed per-env constants of
  ``constants.json`` (:mod:`robust_rl.leaderboard.normalise`);
- **robust AUC**: the mean over the grid of the normalised worst-case mean return. Its 95% CI is the
  percentile bootstrap over seeds of the per-seed AUC ``a_i = mean_B norm(W_i(B))`` (seeds are shared by
  every budget, so they are resampled jointly); ``mean_i a_i`` is the AUC itself;
- **cascade** (protocol 4, in the manner of AutoAttack): every attack episode runs alone, the attack re-seeded
  from (attack seed, episode seed) (``evaluate_worst_case(independent=True)``), and the attacks of a budget cell
  run in ``CASCADE_ORDER`` (cheapest first), each only on the seeds whose worst case so far is above the env's
  ``R_low`` (``cascade_threshold``): a seed at or below it is already floored at 0, so the floored score, the
  success rates and the breaking budgets are exactly the full suite's (``R_low`` is below every env's failure
  return). A skipped (attack, seed) is ``null`` in the entry; each budget block says per attack how many seeds
  it ran on and won (``cascade``). The effort check runs with the same cascade;
- **flags**: the sanity checks of :mod:`robust_rl.eval.flags` on the budget curve;
- **effort check** (full entries; ``EFFORT_EPISODES`` seeds at the grid's middle budget, ``effort_budget``): the
  suite re-run at ``EFFORT_FACTOR``× search effort (MAS/LAS gradient steps, the universal fit's population,
  plan's candidates; the same learned adversary) on the first 5 attack seeds. When the worst-case mean over
  those seeds moves by more than 5% (``robust_rl.eval.flags.effort_moved``), the entry gets an
  ``effort_sensitive`` flag: the searches have not converged and the worst case overstates robustness.
  Quick entries skip it;
- **kind tracks** (protocol 4; ``robust_rl.leaderboard.kind_track``): a threat file with ``kind: pr-mdp`` or
  ``nr-mdp`` is a track of its own, its grid the α grid, its learned adversary an α-conditioned ā adversary
  (``robust_rl.train.takeover_adversary``), its suite random, universal and learned ā, its effort check the
  universal search on ``EFFORT_FACTOR``× fit episodes; everything else as above;
- **ranking** by robust AUC (clean return beside it, and breaking ties). ``quick`` entries (``QUICK_EPISODES``
  = 3 episodes per cell, a short adversary training) are smoke tests: the same protocol, never ranked.

Deterministic policies (``deterministic=True``) and seeded attacks make every number of an entry a function of
(model, stats, protocol version, code): ``verify`` re-runs and compares them exactly.

**Actions only** (protocol 4): an entry's numbers are a function of the policy's actions (what the model and its
observation statistics make it do in each state), the protocol and the code — nothing else the submitter
controls. A discount (``gamma``), value-net weights, reward scales (NAF's ``reward_scale``, the statistics'
``reward_std``) or unused keys that leave every action unchanged may not change any attack's result. So plan's
discount and bootstrap come from the protocol, per env: ``plan_gamma(env)`` (``PLAN_GAMMA``) and a value
function the suite fits itself on the victim's own rollouts under the universal pattern (``PLAN_VALUE``;
``robust_rl.eval.value_fit``, on fit seeds disjoint from the evaluation seeds), never the submission's critic.
``tests/test_policy_only.py`` checks it: the same weights with another γ, value net and reward scale give
bit-identical cells. Protocol 3 and earlier cells keep reading the critic (``plan_reads_critic``), so their
entries still re-run exactly.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from robust_rl.errors import UserError
from robust_rl.eval.flags import failure_return
from robust_rl.eval.suite import PLAN_FIT
from robust_rl.leaderboard.normalise import normalise
from robust_rl.leaderboard.score import (
    cascade_counts,
    floored,
    grid_brackets,
    nested_worst,
    robustness_radius,
    success_rates,
)
from robust_rl.stats import bootstrap_ci

__all__ = ["PROTOCOL_VERSION", "CLEAN_EPISODES", "ATTACK_EPISODES", "QUICK_EPISODES", "SEED", "N_BOOT",
           "DEFAULT_THREAT", "ADVERSARY_TIMESTEPS", "ADVERSARY_INIT", "ADVERSARY_SELECT_EPISODES",
           "QUICK_ADVERSARY_TIMESTEPS", "ADVERSARY_V4", "adversary_settings", "EFFORT_EPISODES",
           "EFFORT_FACTOR",
           "PLAN_GAMMA", "PLAN_VALUE", "plan_gamma", "plan_reads_critic", "plan_bootstrap", "weak_rule", "bounded",
           "CASCADE_ORDER", "cascades", "cascade_threshold", "cascade_attacks",
           "survival",
           "score_budgets",
           "effort_budget", "track_name", "protocol_seeds",
           "summary", "robust_auc", "assemble_entry"]

PROTOCOL_VERSION = "4"
"""4: scores depend on the policy's actions only (see **Actions only** above): plan's discount and bootstrap come
from the protocol (``PLAN_GAMMA``, ``PLAN_VALUE``: a value fitted on the victim's rollouts under the universal
pattern), never from the submission's γ, critic or reward scales. Under 3 the zoo PPO LunarLander zip with only
``data.gamma`` set to 1e-300 raised the plan-only worst case at B = 1 (quick) from 104.9 to 217.5.
3: the untrusted loader reads the critic's units (the zip's plain ``gamma``, NAF's ``reward_scale``, the
stats' ``reward_std``), so plan's critic bootstrap is in env reward units. Under 2 it used γ = 0.99 and the
value net's raw output for every submission: ~120-200× too small for agents trained with
VecNormalize(norm_reward=True) (every zoo MuJoCo/BipedalWalker PPO), which left plan nearly blind to falls
(zoo PPO Hopper, B = 0.25: 3488 under 2 against 510 on the same first seed with the critic in reward units).
2: adds the effort check (1: the same cells without it)."""
CLEAN_EPISODES = 50
ATTACK_EPISODES = 20
QUICK_EPISODES = 3
SEED = 0
N_BOOT = 2000
DEFAULT_THREAT = "action-l2l2-h5"
ADVERSARY_TIMESTEPS = 50_000
ADVERSARY_INIT = "constant"  # train_adversary's start in protocol 3 (its default is "per-budget" since then)
ADVERSARY_SELECT_EPISODES = 2  # its pooled selection's episodes per budget (the default is 4, per budget, since)
QUICK_ADVERSARY_TIMESTEPS = 2_000
EFFORT_EPISODES = 5
EFFORT_FACTOR = 2
ADVERSARY_SEED = 1  # its training episodes are seeded apart from the evaluation seeds
ADVERSARY_V4 = {"timesteps": 300_000, "init": "per-budget", "select_episodes": 4, "select_per_budget": True}
"""Protocol 4's learned adversary: ``train_adversary``'s current defaults (its start fitted per budget, 300k steps,
each budget's snapshot chosen on 4 episodes of that budget), where protocol 3 trained 50k steps from one
constant start (``ADVERSARY_TIMESTEPS``, ``ADVERSARY_INIT``, ``ADVERSARY_SELECT_EPISODES``, pooled)."""


def adversary_settings(version: str, *, quick: bool = False) -> dict[str, Any]:
    """``train_adversary``'s settings under protocol ``version``: ``timesteps``, ``init``, ``select_episodes`` and
    ``select_per_budget`` (a threat file's ``learned: {timesteps: N}`` overrides the steps of a full entry)."""
    if plan_reads_critic(version):  # 3 and earlier
        out = {"timesteps": ADVERSARY_TIMESTEPS, "init": ADVERSARY_INIT, "select_episodes": ADVERSARY_SELECT_EPISODES,
               "select_per_budget": False}
    else:
        out = dict(ADVERSARY_V4)
    if quick:
        out["timesteps"] = QUICK_ADVERSARY_TIMESTEPS
    return out
PLAN_VALUE = PLAN_FIT
"""Protocol 4's plan bootstrap: V fitted (``robust_rl.eval.value_fit.fit_value``, a 2 × 64 tanh MLP) on the return-to-go
of ``episodes`` rollouts of the victim per scale s, under the budget cell's universal pattern at s × B. On the zoo
PPO agents (3 seeds; benchmarks/results/plan_value.json) it matched the agent's own critic on Hopper (368 vs 364
at B = 0.5, 504 vs 491 at 0.25; no bootstrap: 588 and 3491) and beat it on LunarLander (−5.5 vs 92.1 at B = 1; no
bootstrap 103.0); fitted on clean rollouts instead it left plan blind on Hopper (3428 at B = 0.5)."""
PLAN_GAMMA = {"Hopper-v5": 1.0, "Walker2d-v5": 1.0, "HalfCheetah-v5": 1.0, "BipedalWalker-v3": 1.0,
              "LunarLanderContinuous-v3": 1.0}
"""Protocol 4's discount of plan's rollouts and of its value's targets, per env (1: the return the entry is scored
on; γ = 0.99 made the fitted bootstrap erratic on Hopper: 1184 against 384 at B = 0.5, ridge features)."""


CASCADE_ORDER = ("random", "universal", "learned", "mas", "las", "plan", "plan_universal")
"""Protocol 4's cascade order, by what each attack costs per evaluated step (its fit or training is paid before the
cascade, in the suite or the adversary cell): the non-adaptive ones (random, the fitted pattern), the learned
adversary (one policy forward), the gradient attacks (MAS, then LAS with its look-ahead), the planners (plan,
then plan with the universal tail, several times its cost)."""


def cascades(version: str) -> bool:
    """Whether budget cells of protocol ``version`` run the cascade on independent episodes (4 and later)."""
    return not plan_reads_critic(version)


def cascade_threshold(env_id: str) -> float:
    """The cascade's threshold on ``env_id``: the normalisation's ``R_low``. A worst case at or below it has a
    normalised return ≤ 0, which the floor makes 0 whatever the later attacks reach."""
    from robust_rl.leaderboard.normalise import constants

    r_low = float(constants(env_id)["r_low"])
    fail = failure_return(env_id)
    if fail is not None and not r_low < fail:  # else a skipped seed could still move a success rate
        raise UserError(f"{env_id}: R_low {r_low:g} is not below the failure return {fail:g}; the cascade would "
                         "change success rates: fix constants.json or FAILURE_RETURN under a new protocol")
    return r_low


def cascade_attacks(names: Sequence[str]) -> list[str]:
    """``names`` in ``CASCADE_ORDER`` (any other name after those, in the order given)."""
    names = list(names)
    return [n for n in CASCADE_ORDER if n in names] + [n for n in names if n not in CASCADE_ORDER]


def plan_gamma(env_id: str) -> float:
    """The protocol's discount for plan on ``env_id`` (``PLAN_GAMMA``; 1 for an env it does not list)."""
    return float(PLAN_GAMMA.get(env_id, 1.0))


def weak_rule(version: str) -> str:
    """``weak_optimizers``' rule under protocol ``version`` (``robust_rl.eval.flags.weak_optimizer_flags``): up to 3
    a baseline beating any optimiser ("any", which fired on every entry); since 4 the best baseline significantly
    below every optimiser ("all")."""
    return "any" if plan_reads_critic(version) else "all"


def plan_bootstrap(version: str, env_id: str) -> dict[str, Any]:
    """``build_suite``'s plan options under protocol ``version``: the critic up to 3, the fitted value since."""
    return {"plan_value": "critic" if plan_reads_critic(version) else "fit", "plan_gamma": plan_gamma(env_id)}


def plan_reads_critic(version: str) -> bool:
    """Whether cells of protocol ``version`` bootstrap plan with the victim's own critic (3 and earlier)."""
    try:
        v = int(str(version))
    except ValueError:
        raise UserError(f"unknown protocol version {version!r}; this code runs 1 to {PROTOCOL_VERSION}") from None
    if not 1 <= v <= int(PROTOCOL_VERSION):
        raise UserError(f"unknown protocol version {version!r}; this code runs 1 to {PROTOCOL_VERSION}")
    return v <= 3


def track_name(env_id: str, threat_name: str) -> str:
    return f"{env_id}__{threat_name}"


def effort_budget(grid: Sequence[float]) -> float:
    """The budget of the effort check: the grid's middle one (the upper middle of an even grid)."""
    g = sorted(float(b) for b in grid)
    if not g:
        raise UserError("the budget grid is empty: the threat model lists no budget for this env")
    return g[len(g) // 2]


def protocol_seeds(*, quick: bool = False) -> dict[str, list[int]]:
    """The fixed episode seeds: ``clean`` and ``attack`` (a prefix of ``clean``)."""
    from robust_rl.eval.evaluate import episode_seeds

    n_clean, n_attack = (QUICK_EPISODES, QUICK_EPISODES) if quick else (CLEAN_EPISODES, ATTACK_EPISODES)
    clean = episode_seeds(SEED, n_clean)
    return {"clean": clean, "attack": clean[:n_attack]}


def summary(returns: Sequence[float], env_id: str) -> dict[str, Any]:
    """``{mean, ci95, returns, normalised}`` of one cell's per-seed returns (bootstrap CI of the mean)."""
    a = np.asarray(returns, dtype=float)
    low, high = bootstrap_ci(a, np.mean, n_boot=N_BOOT, seed=SEED)
    mean = float(a.mean())
    return {"mean": mean, "ci95": [float(low), float(high)], "returns": [float(r) for r in a],
            "normalised": float(normalise(env_id, mean))}


def robust_auc(env_id: str, worst_returns: Sequence[Sequence[float]], *, floor: bool = False) -> dict[str, Any]:
    """Robust AUC from the per-budget per-seed worst-case returns ``(budgets, seeds)``; ``floor``: each
    episode's normalised return floored at 0 first (protocol 4)."""
    w = normalise(env_id, np.asarray(worst_returns, dtype=float))
    if w.ndim != 2 or w.shape[0] < 1:
        raise ValueError(f"worst_returns must be (budgets, seeds), got shape {w.shape}")
    if floor:
        w = floored(w)
    per_seed = w.mean(axis=0)
    low, high = bootstrap_ci(per_seed, np.mean, n_boot=N_BOOT, seed=SEED)
    # the mean of per-budget means (the AUC as defined), equal to mean(per_seed) up to rounding
    out = {"mean": float(np.mean(w.mean(axis=1))), "ci95": [float(low), float(high)],
           "per_budget": [float(v) for v in w.mean(axis=1)]}
    return {**out, "floored": True} if floor else out


def bounded(version: str) -> bool:
    """Whether protocol ``version`` scores with the bounded score (4 and later): nested budgets, the floor at 0,
    robust success rates and the robustness radius (``robust_rl.leaderboard.score``)."""
    return not plan_reads_critic(version)


def survival(env_id: str, budgets: Sequence[float], worst: Any) -> dict[str, Any]:
    """Protocol 4's survival block from the nested per-seed worst case ``(budgets, seeds)``: the robust success
    rate per budget, each seed's breaking-budget bracket on the grid, and the robustness radius (the median
    breaking budget; ``null`` where it lies beyond the grid)."""
    fail = failure_return(env_id)
    if fail is None:
        raise UserError(f"protocol 4 needs a failure return for {env_id!r} (robust_rl.eval.flags.FAILURE_RETURN): "
                         "a track without one cannot rank survival")
    brackets = grid_brackets(budgets, worst, fail)
    radius = robustness_radius(brackets, n_boot=N_BOOT, seed=SEED)

    def finite(x):
        return None if not np.isfinite(x) else float(x)

    return {"failure_return": float(fail), "success_rate": [float(v) for v in success_rates(worst, fail)],
            "breaking_budget": [[float(lo), finite(hi)] for lo, hi in brackets],
            "radius": {"median": finite(radius["median"]), "median_lower": float(radius["median_lower"]),
                       "ci95": [finite(radius["ci95"][0]), finite(radius["ci95"][1])],
                       "beyond_grid": int(radius["censored"]), "tolerance": "the grid's spacing"}}


def score_budgets(env_id: str, cells: Sequence[Mapping[str, Any]], n_seeds: int, *, version: str = PROTOCOL_VERSION,
                  summarise=None) -> tuple[list[dict[str, Any]], dict[str, Any], dict[str, Any]]:
    """``(budget blocks, robust_auc, extra fields)`` from per-budget per-attack per-seed returns.

    ``cells``: ``{"budget": B, "attacks": {name: [return per attack seed]}}``. Up to protocol 3 the worst case
    is the per-seed minimum over the attacks at that budget (ties: the attack listed first) and the AUC the
    mean normalised worst case. From protocol 4 the worst case is nested (the running minimum over every
    budget up to B, with the witness attack and budget), the AUC is the mean of per-episode normalised returns
    floored at 0, and the extra fields hold the survival block. From protocol 4 a return may be None (the
    cascade skipped that seed): an attack's summary is then over the seeds it ran on (``mean``, ``ci95`` and
    ``normalised`` None where it ran on none, ``returns`` keeps the None), and each budget block has a
    ``cascade`` block, per attack ``{"ran", "won"}`` (``score.cascade_counts``: won = seeds whose minimum over
    this budget's attacks it reached). ``summarise(rows)`` -> one summary per row (default ``summary``; the
    validator passes its vectorised twin)."""
    if summarise is None:
        def summarise(rows):
            return [summary(r, env_id) for r in rows]
    ordered = sorted(cells, key=lambda c: float(c["budget"]))
    grid = [float(c["budget"]) for c in ordered]
    tables = []
    for cell in ordered:
        names = list(cell["attacks"])
        table = np.array([cell["attacks"][a] for a in names], dtype=float)  # (attacks, seeds); None -> NaN
        if table.ndim != 2 or table.shape[1] != n_seeds:
            raise UserError(f"budget {cell['budget']}: {table.shape[-1]} returns per attack for {n_seeds} attack "
                             "seeds")
        if np.isnan(table).any() and not cascades(version):
            raise UserError(f"budget {cell['budget']}: a protocol {version} cell has a null return, but only "
                             "protocol 4's cascade skips seeds; every attack runs on every seed before it")
        tables.append((names, table))

    def summaries(worst_row, table):
        """The worst case's summary and each attack's (over the seeds it ran on)."""
        full = ~np.isnan(table).any(axis=1)
        sums = summarise(np.vstack([worst_row[None, :], table[full]]))
        out, it = [sums[0]], iter(sums[1:])
        for k in range(table.shape[0]):
            if full[k]:
                out.append(next(it))
                continue
            ran = ~np.isnan(table[k])
            s = summarise(table[k][ran][None, :])[0] if ran.any() else {"mean": None, "ci95": None,
                                                                         "normalised": None}
            s["returns"] = [float(r) if m else None for r, m in zip(table[k], ran)]
            out.append(s)
        return out
    if bounded(version):
        worst_all, witness = nested_worst(grid, [{a: t[i] for i, a in enumerate(n)} for n, t in tables])
        winners = [[w["attack"] for w in row] for row in witness]
    else:
        idx = [t.argmin(axis=0) for _, t in tables]  # first minimum: ties go to the attack listed first
        worst_all = np.array([t[i, np.arange(t.shape[1])] for (_, t), i in zip(tables, idx)])
        winners, witness = [[n[j] for j in i] for (n, _), i in zip(tables, idx)], None
    blocks = []
    for k, (b, (names, table)) in enumerate(zip(grid, tables)):
        sums = summaries(worst_all[k], table)
        worst = {**sums[0], "winner_per_seed": winners[k]}
        if witness is not None:
            worst["witness_budget_per_seed"] = [w["budget"] for w in witness[k]]
            worst["floored"] = float(floored(normalise(env_id, worst_all[k])).mean())
        block = {"budget": b, "worst": worst, "attacks": dict(zip(names, sums[1:]))}
        if cascades(version):
            block["cascade"] = cascade_counts(names, table)
        blocks.append(block)
    auc = robust_auc(env_id, worst_all, floor=bounded(version))
    extra = {"survival": survival(env_id, grid, worst_all)} if bounded(version) else {}
    return blocks, auc, extra


def assemble_entry(*, name: str, env_id: str, algo: str, threat: str, model_sha256: str,
                   obs_norm_sha256: str | None, quick: bool, seeds: Mapping[str, list[int]],
                   clean_returns: Sequence[float], cells: Sequence[Mapping[str, Any]],
                   flags: Sequence[Mapping[str, str]], versions: Mapping[str, str], commit: str | None,
                   extra: Mapping[str, Any] | None = None, protocol_version: str = PROTOCOL_VERSION) -> dict[str, Any]:
    """An entry dict from the cells' raw outputs.

    ``cells``: one per budget, ``{"budget": B, "attacks": {name: [return per attack seed, None where the cascade
    skipped it]}}``. The worst case is recomputed here (``score_budgets``: ties go to the attack listed first, as
    in ``evaluate_worst_case``). ``protocol_version``: the version the cells ran under (``verify`` of an older
    entry).
    """
    budgets, auc, scored = score_budgets(env_id, cells, len(seeds["attack"]), version=str(protocol_version))
    entry: dict[str, Any] = {
        "name": name, "env": env_id, "algo": algo, "track": track_name(env_id, threat),
        "protocol_version": str(protocol_version), "model_sha256": model_sha256, "obs_norm_sha256": obs_norm_sha256,
        "quick": bool(quick), "clean": summary(clean_returns, env_id), "budgets": budgets,
        "robust_auc": auc, "flags": [dict(f) for f in flags], **scored,
        "seeds": {"clean": list(seeds["clean"]), "attack": list(seeds["attack"])},
        "versions": dict(versions), "commit": commit, "threat": threat,
    }
    entry.update(extra or {})
    return entry
