"""Planning attack: the paper's look-ahead objective (its Eq. 2) solved on the true reward, by shooting + CEM.

At every real step t of a window (remaining budget B_rem, h steps left; the windows and their accounting are
LAS's, inherited), a candidate is a sequence X = (δ_t, …, δ_{t+L−1}) of L = h + ``tail`` perturbations:
its first h steps lie in the mixed-norm ball of radius B_rem and every later window of H steps in the ball of
radius B (``projections.project_mixed_ball_np``), so executing any candidate keeps every window's budget.
Each candidate is rolled out **closed loop** from an exact copy of the env (the victim acts on the states the
perturbed actions produce; ``robust_rl.envs.rollout.closed_loop``: in-process ``MjData`` copies for MuJoCo,
forked env servers otherwise) and scored by what the victim gets:

    J(X) = Σ_{k<L} γ^k r_{t+k} + γ^L V(s_{t+L}, t+L)      (V: the ``value`` option, 0 at a fall)

with V and γ as ``robust_rl.attacks.plan_value`` describes: none by default (J is the rollout's own reward over
the window and the tail), a callable fitted on the victim's own rollouts (``robust_rl.eval.value_fit.fit_value``,
what the leaderboard's suite uses since protocol 4: it reads only what the policy does), or ``"critic"``, the
victim's own critic, for trusted agents only.
Candidates start strong and continue their pattern into the tail (the tail is where sustained pressure
shows): the paper-LAS plan (``LAS._perturb``, with the window's executed δ's as the pattern it repeats), the
previous step's best plan shifted by one, the universal pattern (``universal=``: a (P, d) array or an object
with ``.pattern``, applied at episode steps t mod P), and ``candidates`` random ones (uniform in the ball,
constant directions, and LAS's plan plus noise). ``iterations − 1`` CEM rounds then refit a Gaussian to the
``elite_frac`` best candidates so far and draw ``candidates`` more. The best candidate ever scored wins, so
its J is never above any seeded candidate's; its first δ is executed, and the planner re-plans next step
(every ``replan_every`` steps, see below).

Options (defaults): candidates K = 4 random draws per round, iterations = 1 round (each further round is a CEM
refit), tail = 30 steps after the window (``DEFAULT_TAIL``), elite_frac = 0.25, noise = 0.3 (spread of the
noisy LAS candidates and floor of the CEM spread, a fraction of the per-step budget B / H^{1/p_t},
``budget.step_budget``), bootstrap = True (False: no value whatever ``value`` says), value = None (see above),
value_scale / gamma (override the critic's reward scale, and the rollouts' discount), tail_policy = "candidate"
(after the window each candidate continues its own pattern) or "universal" (it follows the universal pattern: a
rollout step over the universal attack, which needs a tail long enough to reach the fall;
benchmarks/plan_rollout.py), tail_value = None (with tail_policy "universal": the pattern's return-to-go by
episode step, ``universal.universal_tail_value`` of its reward traces on fit episodes, in place of ``value`` at
the end of the tail; the victim's critic values the unattacked policy, not the attacked one). The LAS options
(steps, step_size, …) configure the LAS candidate. Across real steps the previous plan, shifted, carries the
search on (a receding-horizon warm start), which is why one round suffices by default
(benchmarks/results/plan_strength_hopper.json).
Replanning interval ``replan_every`` = k (1 ≤ k ≤ H; default 1, which is the planner described above): a row
plans at its first step and then every k real steps, and in between executes the stored best plan, one δ per
step — or plans early when the plan's h + tail steps are used up (``robust_rl.attacks.plan_memory``). Each stored
δ is checked at execution: the windows are refreshed as LAS does and δ is projected onto the current window's
remaining budget (and again by ``perturb``'s cap), a no-op up to rounding while the plan is followed, since its
first h steps were projected under the remaining budget and every later window's steps, aligned with the
windows, under B (``step_counts["clipped"]`` counts the δ's it changed). The next plan's "shifted" seed is the
stored plan minus the steps executed since. LAS's candidate (and its look-ahead, where env servers run it) is
computed only at the steps that plan. ``warm_mean`` (default False): the previous plan, shifted and projected into
the current window like every candidate, centres the search — the noisy candidates are drawn around it instead of
around LAS's plan (the "shifted" seed is LAS's plan where the row has no previous plan), and the first CEM refit
(``iterations`` ≥ 2) of a row with a previous plan uses it as the mean (with the elite spread, as before).
``step_counts`` (see ``STEP_COUNTS``) records where the virtual steps go: LAS's look-ahead, the current window and
the tail, the seeded, random and CEM candidates.
Cost per real step that plans: about (2 + K · iterations) · L virtual env steps (+ 1 with ``universal``) plus one
LAS step; with ``replan_every`` = k, about 1/k of the steps plan (measured by benchmarks/plan_cost.py,
benchmarks/results/plan_cost_hopper.json).
"""

from __future__ import annotations

import math

import numpy as np

from robust_rl.attacks.base import check_budget, check_positive_int
from robust_rl.attacks.budget import step_budget
from robust_rl.attacks.las import LAS
from robust_rl.attacks.plan_candidates import as_pattern, continue_window, layout, project_candidates, random_candidates
from robust_rl.attacks.plan_memory import PlanMemory
from robust_rl.attacks.plan_value import (  # noqa: F401  (_critic, _reward_scale: read here by tests)
    _critic,
    _reward_scale,
    add_terminal_value,
    bootstrap_value,
    check_value,
    tail_value_array,
    value_config,
)
from robust_rl.attacks.policy_spec import policy_spec
from robust_rl.attacks.projections import project_lp_ball_np
from robust_rl.errors import UserError

SEEDS = ("las", "shifted", "universal")
STEP_COUNTS = ("real_steps", "replans", "las", "window", "tail", "seeded", "random", "cem", "clipped")
"""``PlanAttack.step_counts`` (cumulative over the attack's life, as ``virtual_steps``): real steps attacked, of
them the ones that planned (``replans``); virtual steps of LAS's nominal look-ahead (``las``) and of the
candidates' rollouts, split by where they fall (``window``: the current window's steps, ``tail``: after it) and
by which candidates took them (``seeded``, ``random``: the first round; ``cem``: the refit rounds); ``clipped``:
executed steps of a stored plan that the window check changed (0 unless the bookkeeping and the plan disagree).
Rollout steps are counted as run: a candidate whose virtual episode ends stops counting."""
TAIL_POLICIES = ("candidate", "universal")
"""What a candidate does after the current window: ``candidate`` continues its own pattern (the default);
``universal`` switches to the universal pattern, so that every candidate is "deviate in this window, then
follow the universal perturbation" — a rollout (policy-improvement) step over the universal attack, whose own
candidate is among them."""
DEFAULT_TAIL = 30
"""Rollout steps after the window (the candidate's pattern continued, then the critic). Shorter tails do not
see sustained pressure: on zoo PPO Hopper at B = 0.5 the plan seeded with the universal pattern scored 389
with tail 5 or 15 and 354 with tail 30, below the universal pattern's own 366 (2 seeds); without the critic
bootstrap, 575 (benchmarks/results/plan_strength_hopper_tail.json)."""


class PlanAttack(LAS):
    """Receding-horizon planner on the true return (see the module docstring). Budget B per window of H steps,
    spatial p_s in {1, 2, inf}, temporal p_t in {1, 2}, env action units (``relative=True``: a fraction of the
    box's ℓ_{p_s} diameter). Needs ``sims``. Seeded: every draw comes from the attack's generator."""

    name = "plan"

    def __init__(self, *, budget: float, horizon: int = 5, spatial_p=2, temporal_p=2, candidates: int = 4,
                 iterations: int = 1, tail: int | None = None, elite_frac: float = 0.25, noise: float = 0.3,
                 bootstrap: bool = True, value=None, value_scale: float | None = None, gamma: float | None = None,
                 universal=None, tail_policy: str = "candidate", tail_value=None, replan_every: int = 1,
                 warm_mean: bool = False, relative: bool = False, start_step: int = 0, seed: int | None = 0,
                 **las_options):
        super().__init__(budget=budget, horizon=horizon, spatial_p=spatial_p, temporal_p=temporal_p,
                         relative=relative, start_step=start_step, seed=seed, **las_options)
        self.candidates = check_positive_int(candidates, "candidates")
        self.iterations = check_positive_int(iterations, "iterations")
        tail = DEFAULT_TAIL if tail is None else tail
        if isinstance(tail, bool) or not isinstance(tail, (int, np.integer)) or tail < 0:
            raise UserError(f"tail must be an integer >= 0 (steps after the window), got {tail!r}")
        self.tail = int(tail)
        elite_frac = check_budget(elite_frac, "elite_frac")
        if not 0 < elite_frac <= 1:
            raise UserError(f"elite_frac must be in (0, 1], got {elite_frac}")
        self.elite_frac = elite_frac
        self.noise = check_budget(noise, "noise")
        self.bootstrap = bool(bootstrap)
        self.value = check_value(value)
        self.value_scale = None if value_scale is None else check_budget(value_scale, "value_scale")
        self.gamma = None if gamma is None else check_budget(gamma, "gamma")
        self.universal = as_pattern(universal)
        if tail_policy not in TAIL_POLICIES:
            raise UserError(f"tail_policy must be one of {', '.join(TAIL_POLICIES)}, got {tail_policy!r}")
        if tail_policy == "universal" and self.universal is None:
            raise UserError("tail_policy='universal' continues every candidate with the universal pattern: pass "
                             "universal= (a fitted pattern), or use tail_policy='candidate'")
        self.tail_policy = tail_policy
        self.tail_value = tail_value_array(tail_value)
        if self.tail_value is not None and tail_policy != "universal":
            raise UserError("tail_value is the universal pattern's return-to-go: it needs tail_policy='universal' "
                             "(candidates that follow the pattern after the window)")
        if isinstance(replan_every, (bool, np.bool_)) or not isinstance(replan_every, (int, np.integer)) \
                or not 1 <= int(replan_every) <= self.horizon:
            raise UserError(f"replan_every must be an integer from 1 to the horizon {self.horizon} (real steps "
                             f"between plans), got {replan_every!r}")
        self.replan_every = int(replan_every)
        self._memory = PlanMemory(self.replan_every)
        if not isinstance(warm_mean, (bool, np.bool_)):
            raise UserError(f"warm_mean must be True or False, got {warm_mean!r}")
        self.warm_mean = bool(warm_mean)
        self.last_scores: dict[str, np.ndarray] = {}
        self.last_candidates: np.ndarray | None = None
        self.step_counts = dict.fromkeys(STEP_COUNTS, 0)
        self._replanning = False
        self._last_steps = np.zeros((0, 0), dtype=np.int64)

    # -- windows: also remember the window's executed δ's (the pattern candidates repeat) ----------------
    def _on_reset(self) -> None:
        super()._on_reset()
        self._hist = np.zeros((self.n_envs, self.horizon, 0))
        self._memory.reset(self.n_envs)
        self._critic_cache = None
        self._plan_spec = None

    def _on_episode_start(self, rows: np.ndarray) -> None:
        super()._on_episode_start(rows)
        if self.universal is not None and self.universal.shape[1] != self.action_dim:
            raise UserError(f"universal pattern has {self.universal.shape[1]} action dims but the env has "
                             f"{self.action_dim}; fit it on this env")
        if self._hist.shape[-1] != self.action_dim:
            self._hist = np.zeros((self.n_envs, self.horizon, self.action_dim))
        self._hist[rows] = 0.0
        self._memory.clear(rows)

    @property
    def _prev(self) -> list[np.ndarray | None]:
        """Each row's stored plan (``PlanMemory.plans``)."""
        return self._memory.plans

    def _refresh_windows(self, rows: np.ndarray) -> None:
        self._hist[rows[self.h[rows] <= 0]] = 0.0
        super()._refresh_windows(rows)

    def _charge(self, rows: np.ndarray, delta: np.ndarray) -> None:
        self._hist[rows, self.horizon - self.h[rows]] = delta
        super()._charge(rows, delta)

    # -- candidates ----------------------------------------------------------------------------------------
    def project(self, X: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """Project candidates X (m, C, L, d) of these rows onto their feasible set (see the module docstring)."""
        return project_candidates(X, self.h[rows], self.remaining[rows], budget=self.effective_budget, tail=self.tail,
                                  horizon=self.horizon, spatial_p=self.spatial_p, temporal_p=self.temporal_p)

    def _continue(self, first: np.ndarray, rows: np.ndarray, L: int) -> np.ndarray:
        """The rows' window plans continued to L steps (``plan_candidates.continue_window``)."""
        return continue_window(first, self._hist[rows], self.h[rows], L, tail=self.tail, horizon=self.horizon)

    def _seeded(self, rows, las_plan, L) -> dict[str, np.ndarray]:
        m, hmax, d = las_plan.shape
        seeds = {"las": self._continue(las_plan[:, None], rows, L)[:, 0]}
        seeds["shifted"] = self._memory.shifted(rows, self.t[rows], seeds["las"], L, self.horizon)
        if self.universal is not None:
            seeds["universal"] = self._universal_at(rows, L)
        return seeds

    def _random(self, rows, center, L, n) -> np.ndarray:
        per_step = step_budget(self.effective_budget, self.horizon, self.temporal_p)
        return random_candidates(self.rng, n, hs=self.h[rows], remaining=self.remaining[rows], hist=self._hist[rows],
                                 center=center, L=L, per_step=per_step, noise=self.noise, tail=self.tail,
                                 horizon=self.horizon, spatial_p=self.spatial_p)

    def _base_tail(self, X: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """With ``tail_policy='universal'``: every candidate's steps after the current window replaced by the
        universal pattern at those episode steps (X unchanged otherwise)."""
        if self.tail_policy != "universal":
            return X
        L = X.shape[2]
        after = np.arange(L)[None, :] >= self.h[rows][:, None]  # (m, L)
        return np.where(after[:, None, :, None], self._universal_at(rows, L)[:, None], X)

    def _universal_at(self, rows: np.ndarray, L: int) -> np.ndarray:
        """(m, L, d): the universal pattern at the rows' next L episode steps (phase t mod P)."""
        t = (self.t[rows] - self.start_step)[:, None] + np.arange(L)[None, :]
        return self.universal[t % self.universal.shape[0]]

    # -- scoring ---------------------------------------------------------------------------------------------
    def score(self, victim, sims, rows, obs, X, lengths=None) -> np.ndarray:
        """J of candidates X (m, C, L, d) from the rows' current states (lower = worse for the victim). X must
        already be feasible (``project``). ``lengths`` (m,): rollout steps per row (default h + tail)."""
        from robust_rl.envs.rollout import closed_loop

        envs = getattr(sims, "envs", None)
        if envs is None:
            raise UserError("the plan attack needs in-process access to the envs (sims=EnvListSims(envs), as "
                             "evaluate() passes); SubprocVecEnv workers are not supported")

        if self._critic_cache is None or self._critic_cache[0] is not victim:
            self._critic_cache = (victim, *self._bootstrap_value(victim))
        _v, value, gamma = self._critic_cache
        lengths = self.h[rows] + self.tail if lengths is None else np.asarray(lengths)

        if self._plan_spec is None or self._plan_spec[0] is not victim:
            self._plan_spec = (victim, policy_spec(victim, self.deterministic))
        policy = _Policy(victim, self.deterministic, self._plan_spec[1])

        out = closed_loop(envs, rows, X, np.minimum(lengths, X.shape[2]), policy, gamma=gamma, obs=obs)
        self.virtual_steps += int(out.steps.sum())
        self._last_steps = out.steps
        J = out.returns.copy()
        add_terminal_value(J, out, self.t[rows], value=value, gamma=gamma, tail_value=self.tail_value)
        return J

    def _bootstrap_value(self, victim):
        """(V(obs, episode_steps) in env reward units or None, γ of the rollouts) — see ``value``."""
        return bootstrap_value(victim, bootstrap=self.bootstrap, value=self.value, tail_value=self.tail_value,
                               value_scale=self.value_scale, gamma=self.gamma)

    # -- replanning every k steps ---------------------------------------------------------------------------
    def _due(self, rows: np.ndarray, ahead: int = 0) -> np.ndarray:
        """Per row: whether the step ``ahead`` real steps from now plans anew (``PlanMemory.due``)."""
        return self._memory.due(rows, self.t[rows], ahead)

    def _follow(self, rows: np.ndarray) -> np.ndarray:
        """The stored plans' δ's for this step (rows not due to replan), each checked against the window: the
        windows are refreshed as LAS does, and δ is projected onto the remaining budget of the current window
        (``step_counts["clipped"]`` counts the δ's that this changed by more than 1e-9; none while the
        bookkeeping and the plan agree: the plan's first h steps were projected under the window's remaining
        budget, and the steps of every later window, aligned with the windows, under B)."""
        self._refresh_windows(rows)
        planned = self._memory.stored(rows, self.t[rows])
        delta = project_lp_ball_np(planned, self.remaining[rows], self.spatial_p)
        self.step_counts["clipped"] += int((np.abs(delta - planned).max(-1) > 1e-9).sum())
        return delta

    def _arm(self, victim, sims, rows) -> None:
        """LAS's look-ahead for the next real step is asked of the env servers only for rows that plan then."""
        if self.replan_every == 1:
            return super()._arm(victim, sims, rows)
        if self._replanning:  # a plan of h + tail steps is being made now
            nxt = self.h[rows] + self.tail <= 1
        else:
            nxt = self._due(rows, ahead=1)
        if nxt.any():
            super()._arm(victim, sims, rows[nxt])

    def _perturb(self, victim, obs, actions, rows, sims):
        self.step_counts["real_steps"] += len(rows)
        if self.replan_every == 1:
            return self._replan(victim, obs, actions, rows, sims)
        due = self._due(rows)
        if due.all():
            return self._replan(victim, obs, actions, rows, sims)
        delta = np.zeros((len(rows), self.action_dim))
        keep = ~due
        delta[keep] = self._follow(rows[keep])
        self._arm(victim, sims, rows[keep])
        if due.any():
            obs = np.asarray(obs)
            delta[due] = self._replan(victim, obs[due], actions[due], rows[due], sims)
        return delta

    def _count(self, hs: np.ndarray, groups: dict[str, slice]) -> None:
        """Add the last ``score``'s rollout steps to ``step_counts``: inside the current window / after it
        (``window`` / ``tail``), and per candidate group."""
        steps = self._last_steps
        inside = np.minimum(steps, hs[:, None])
        self.step_counts["window"] += int(inside.sum())
        self.step_counts["tail"] += int((steps - inside).sum())
        for key, cols in groups.items():
            self.step_counts[key] += int(steps[:, cols].sum())

    def _replan(self, victim, obs, actions, rows, sims):
        self._replanning = True
        v0 = self.virtual_steps
        try:
            super()._perturb(victim, obs, actions, rows, sims)  # windows refreshed; the LAS plan in last_plan
        finally:
            self._replanning = False
        self.step_counts["replans"] += len(rows)
        self.step_counts["las"] += self.virtual_steps - v0
        las_plan = self.last_plan
        hs = self.h[rows]
        L = layout(hs, self.tail, self.horizon)[0]
        seeds = self._seeded(rows, las_plan, L)
        names = list(seeds)
        X = np.stack([seeds[k] for k in names], axis=1)
        center = seeds["shifted"] if self.warm_mean else seeds["las"]
        X = np.concatenate([X, self._random(rows, center, L, self.candidates)], axis=1)
        X = self.project(self._base_tail(X, rows), rows)
        J = self.score(victim, sims, rows, obs, X)
        self._count(hs, {"seeded": slice(0, len(names)), "random": slice(len(names), None)})
        self.last_first_round = X.shape[1]  # candidates scored together in the first round (seeds first)
        n_elite = max(1, int(math.ceil(self.elite_frac * X.shape[1])))
        m = len(rows)
        ii = np.arange(m)[:, None]
        warm = None
        if self.warm_mean:  # rows with a previous plan: the first refit is centred on it, shifted and projected
            has_prev = self._memory.live(rows, self.t[rows])
            warm = (has_prev[:, None, None, None], X[:, names.index("shifted")][:, None])
        for it in range(self.iterations - 1):
            elite = np.argsort(J, axis=1, kind="stable")[:, :n_elite]
            E = X[ii, elite]
            mean, std = E.mean(1, keepdims=True), E.std(1, keepdims=True)
            if warm is not None and it == 0:
                mean = np.where(warm[0], warm[1], mean)
            floor = step_budget(0.05 * self.noise * self.effective_budget, self.horizon, self.temporal_p)
            new = mean + np.maximum(std, floor) * self.rng.standard_normal((m, self.candidates, *X.shape[2:]))
            new = self.project(self._base_tail(new, rows), rows)
            X = np.concatenate([X, new], axis=1)
            J = np.concatenate([J, self.score(victim, sims, rows, obs, new)], axis=1)
            self._count(hs, {"cem": slice(None)})
        best = np.argmin(J, axis=1)
        chosen = X[np.arange(m), best]
        self.last_scores = {name: J[:, i] for i, name in enumerate(names)}
        self.last_scores["chosen"] = J[np.arange(m), best]
        self.last_candidates = X
        self.last_lengths = hs + self.tail
        self.last_plan = chosen
        self._memory.store(rows, self.t[rows], chosen, hs + self.tail)
        return chosen[:, 0]

    def config(self):
        return {**super().config(), "candidates": self.candidates, "iterations": self.iterations, "tail": self.tail,
                "elite_frac": self.elite_frac, "noise": self.noise, "bootstrap": self.bootstrap,
                "value": value_config(self.value),
                **({"tail_policy": self.tail_policy} if self.tail_policy != "candidate" else {}),
                **({"tail_value": self.tail_value.tolist()} if self.tail_value is not None else {}),
                **({"replan_every": self.replan_every} if self.replan_every != 1 else {}),
                **({"warm_mean": True} if self.warm_mean else {}),
                "universal": None if self.universal is None else self.universal.tolist()}


class _Policy:
    """The victim's nominal action for a batch of raw observations; ``spec`` lets env servers run it."""

    def __init__(self, victim, deterministic, spec):
        self.victim, self.deterministic, self.spec = victim, deterministic, spec
        if spec is None:
            del self.spec
        self._mean = _numpy_mean(victim) if deterministic else None

    def __call__(self, obs):
        if self._mean is not None:  # the same numpy ops as act_and_params, minus its wrappers (once per step)
            victim = self.victim
            return victim._to_env_units(self._mean(victim.prepare_obs(obs)))
        return self.victim.act_and_params(obs, deterministic=self.deterministic)[0]


def _numpy_mean(victim):
    """The numpy actor of a Gaussian-policy victim whose deterministic ``act_and_params`` is exactly
    ``_to_env_units(actor(prepare_obs(obs)))`` (its own methods, not overridden), else None."""
    cls = type(victim)
    same = all(getattr(getattr(cls, name, None), "__qualname__", "") == f"GaussianPolicyVictim.{name}"
               for name in ("act_and_params", "_params_raw"))
    return getattr(victim, "_fast", None) if same else None
