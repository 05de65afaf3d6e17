"""Planning attack: the paper's look-ahead objective (its Eq. 2) solved on the true reward, by shooting + CEM.

At every real step t of a window (remaining budget B_rem, h steps left; the windows and their accounting are
LAS's, inherited), a candidate is a sequence X = (δ_t, …, δ_{t+L−1}) of L = h + ``tail`` perturbations:
its first h steps lie in the mixed-norm ball of radius B_rem and every later window of H steps in the ball of
radius B (``projections.project_mixed_ball_np``), so executing any candidate keeps every window's budget.
Each candidate is rolled out **closed loop** from an exact copy of the env (the victim acts on the states the
perturbed actions produce; ``robust_rl.envs.rollout.closed_loop``: in-process ``MjData`` copies for MuJoCo,
forked env servers otherwise) and scored by what the victim gets:

    J(X) = Σ_{k<L} γ^k r_{t+k} + γ^L V(s_{t+L}, t+L)      (V: the ``value`` option, 0 at a fall)

with V (``value``): None, the default — no bootstrap, J is the rollout's own reward over the window and the
tail, γ = 1 (or ``gamma``); a callable ``V(obs, episode_steps)`` in env reward units, such as the value
``robust_rl.eval.value_fit.fit_value`` fits on the victim's own rollouts (what the leaderboard's suite uses since
protocol 4: it reads only what the policy does), γ = its ``gamma``; or ``"critic"``, the victim's own critic, for
trusted agents only: the PPO value net (in env reward units: VecNormalize's reward scale undone, observations
normalised as the victim does) or NAF's V(s) / reward_scale, γ = the victim's discount (1 without a critic).
A critic reads what the agent says about itself (its γ, value weights, reward scales), not only what it does:
under protocol 3 the zoo PPO LunarLander zip with ``data.gamma`` = 1e-300 raised plan's worst case at B = 1
from 104.9 to 217.5 without changing one action.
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
noisy LAS candidates and floor of the CEM spread, a fraction of the per-step budget B / H^{1/p_t}),
bootstrap = True (False: no value whatever ``value`` says), value = None (see above), value_scale / gamma
(override the critic's reward scale, and the rollouts' discount), tail_policy = "candidate" (after the window
each candidate continues its own pattern) or "universal" (it follows the universal pattern: a rollout step over
the universal attack; with a tail long enough to reach the fall it beats the pattern where the default does
not — zoo PPO Walker2d B = 0.25, tail 120, 5 seeds: 298.5 against the pattern's 332.0 and the default plan's
373.0 (with the critic), at about 5× the default's cost; benchmarks/plan_rollout.py), tail_value = None (with
tail_policy "universal": the pattern's return-to-go by episode step, ``universal.universal_tail_value`` of its
reward traces on fit episodes, in place of ``value`` at the end of the tail; the victim's critic values the
unattacked policy, not the attacked one). The LAS options (steps, step_size, …) configure the LAS candidate.
Across real steps the previous plan, shifted, carries the search on (a receding-horizon warm start), which is
why one round suffices by default: on zoo PPO Hopper at B = 0.5 (ℓ2/ℓ2, H = 5, tail 5), K = 8 with 2 rounds
scored the same as K = 4 with 1 round at 2.4× the cost (benchmarks/results/plan_strength_hopper.json).
Replanning interval ``replan_every`` = k (1 ≤ k ≤ H; default 1, which is the planner described above): a row
plans at its first step and then every k real steps, and in between executes the stored best plan, one δ per
step — or plans early when the plan's h + tail steps are used up. Each stored δ is checked at execution: the
windows are refreshed as LAS does and δ is projected onto the current window's remaining budget (and again by
``perturb``'s cap), a no-op up to rounding while the plan is followed, since its first h steps were projected under
the remaining budget and every later window's steps, aligned with the windows, under B
(``step_counts["clipped"]`` counts the δ's it changed). The next plan's "shifted" seed is the stored plan minus the
steps executed since. LAS's candidate (and its look-ahead, where env servers run it) is computed only at the
steps that plan. ``warm_mean`` (default False): the previous plan, shifted and projected into the current
window like every candidate, centres the search — the noisy candidates are drawn around it instead of around
LAS's plan (the "shifted" seed is LAS's plan where the row has no previous plan), and the first CEM refit
(``iterations`` ≥ 2) of a row with a previous plan uses it as the mean (with the elite spread, as before).
``step_counts`` (see ``STEP_COUNTS``) records where the virtual steps go: LAS's look-ahead, the current window and
the tail, the seeded, random and CEM candidates.
Cost per real step that plans: about (2 + K · iterations) · L virtual env steps (+ 1 with ``universal``) plus one
LAS step; with ``replan_every`` = k, about 1/k of the steps plan. On zoo PPO Hopper (B = 0.5, one env;
benchmarks/plan_cost.py, CPU time, 2 shared cores): the defaults run ≈ 200 virtual steps, 73–96× a nominal
step over three runs (103–133× through gymnasium's ``step``, the reference path, in the same runs: 1.3–1.4×
slower), of which ``mj_step`` alone is 46–73×, the floor while results stay bit-identical (the rollout policy is
8–10×, LAS 3–4×); tail 5 ≈ 50 virtual steps, 28× (benchmarks/results/plan_cost_hopper.json).
"""

from __future__ import annotations

import math
import pickle

import numpy as np
import torch

from robust_rl.attacks.base import check_budget, check_positive_int
from robust_rl.attacks.las import LAS
from robust_rl.attacks.policy_spec import policy_spec
from robust_rl.attacks.projections import project_lp_ball_np, project_mixed_ball_np
from robust_rl.attacks.sampling import uniform_sphere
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


def _critic(victim, value_scale, gamma):
    """(V(obs) -> env reward units, γ) for a victim with a critic, else (None, 1.0)."""
    policy = getattr(victim, "policy", None)
    model = getattr(victim, "model", None)
    g = float(getattr(model, "gamma", 0.99)) if gamma is None else float(gamma)
    if policy is not None and hasattr(policy, "naf_terms"):
        scale = 1.0 / float(getattr(model, "reward_scale", 1.0)) if value_scale is None else float(value_scale)

        def v_naf(obs):
            with torch.no_grad():
                value = policy.naf_terms(victim.obs_tensor(obs))[0]
            return value.to(torch.float64).reshape(-1).numpy() * scale

        return v_naf, g
    if policy is not None and hasattr(policy, "predict_values"):
        scale = _reward_scale(victim) if value_scale is None else float(value_scale)

        def v_ppo(obs):
            with torch.no_grad():
                value = policy.predict_values(victim.obs_tensor(obs))
            return value.to(torch.float64).reshape(-1).numpy() * scale

        return v_ppo, g
    return None, 1.0


def _reward_scale(victim) -> float:
    """VecNormalize's return std, by which PPO's value net was trained on scaled rewards (1 if not)."""
    scale = getattr(victim, "reward_scale", None)
    if scale is not None:
        return float(scale)
    path = getattr(victim, "vecnormalize_path", None)
    if not path:
        return 1.0
    with open(path, "rb") as fh:
        vn = pickle.load(fh)  # the same statistics file the victim's loader already read
    if not getattr(vn, "norm_reward", False):
        return 1.0
    return float(np.sqrt(vn.ret_rms.var + vn.epsilon))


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
        if value is not None and value != "critic" and not callable(value):
            raise UserError(f"value must be None (no bootstrap), 'critic' (the victim's own critic: trusted agents "
                             f"only) or a callable V(obs, episode_steps) such as fit_value's, got {value!r}")
        self.value = value
        self.value_scale = None if value_scale is None else check_budget(value_scale, "value_scale")
        self.gamma = None if gamma is None else check_budget(gamma, "gamma")
        self.universal = _pattern(universal)
        if tail_policy not in TAIL_POLICIES:
            raise UserError(f"tail_policy must be one of {', '.join(TAIL_POLICIES)}, got {tail_policy!r}")
        if tail_policy == "universal" and self.universal is None:
            raise UserError("tail_policy='universal' continues every candidate with the universal pattern: pass "
                             "universal= (a fitted pattern), or use tail_policy='candidate'")
        self.tail_policy = tail_policy
        self.tail_value = _tail_value(tail_value)
        if self.tail_value is not None and tail_policy != "universal":
            raise UserError("tail_value is the universal pattern's return-to-go: it needs tail_policy='universal' "
                             "(candidates that follow the pattern after the window)")
        if isinstance(replan_every, (bool, np.bool_)) or not isinstance(replan_every, (int, np.integer)) \
                or not 1 <= int(replan_every) <= self.horizon:
            raise UserError(f"replan_every must be an integer from 1 to the horizon {self.horizon} (real steps "
                             f"between plans), got {replan_every!r}")
        self.replan_every = int(replan_every)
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
        self._prev: list[np.ndarray | None] = [None] * self.n_envs
        self._plan_t = np.zeros(self.n_envs, dtype=np.int64)  # episode step at which each row's plan was made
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
        for r in rows:
            self._prev[int(r)] = None

    def _refresh_windows(self, rows: np.ndarray) -> None:
        self._hist[rows[self.h[rows] <= 0]] = 0.0
        super()._refresh_windows(rows)

    def _charge(self, rows: np.ndarray, delta: np.ndarray) -> None:
        self._hist[rows, self.horizon - self.h[rows]] = delta
        super()._charge(rows, delta)

    # -- candidates ----------------------------------------------------------------------------------------
    def _layout(self, hs):
        """Per row and rollout step k: window block b (0 = the current window) and position p in it."""
        L = int(hs.max()) + self.tail
        k, h = np.arange(L)[None, :], hs[:, None]
        block = np.where(k < h, 0, 1 + (k - h) // self.horizon)
        pos = np.where(k < h, k, (k - h) % self.horizon)
        return L, block, pos

    def project(self, X: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """Project candidates X (m, C, L, d) of these rows onto their feasible set (see the module docstring)."""
        hs = self.h[rows]
        m, C, L, d = X.shape
        _L, block, pos = self._layout(hs)
        block, pos = block[:, :L], pos[:, :L]
        nb = int(block.max()) + 1
        Y = np.zeros((m, C, nb, self.horizon, d))
        ii = np.arange(m)[:, None]
        Y[ii, :, block, pos] = X.transpose(0, 2, 1, 3)
        radius = np.full((m, 1, nb), self.effective_budget)
        radius[:, 0, 0] = self.remaining[rows]
        Y = project_mixed_ball_np(Y, radius, self.spatial_p, self.temporal_p)
        return Y[ii, :, block, pos].transpose(0, 2, 1, 3)

    def _continue(self, first: np.ndarray, rows: np.ndarray, L: int) -> np.ndarray:
        """(m, C, hmax, d) plans for the current window (row i: its first h_i steps) -> (m, C, L, d): the
        window's pattern (the δ's executed in it so far, then the plan) repeated in every later window."""
        hs = self.h[rows]
        m, C, hmax, d = first.shape
        window = np.broadcast_to(self._hist[rows][:, None], (m, C, self.horizon, d)).copy()
        ri, ki = np.nonzero(np.arange(hmax)[None, :] < hs[:, None])
        window[ri, :, self.horizon - hs[ri] + ki] = first[ri, :, ki]
        _L, _block, pos = self._layout(hs)
        ii = np.arange(m)[:, None]
        tail = window[ii, :, pos[:, :L]].transpose(0, 2, 1, 3)
        k = np.arange(L)[None, :]
        head = first[ii, :, np.minimum(k, hmax - 1)].transpose(0, 2, 1, 3)
        return np.where((k < hs[:, None])[:, None, :, None], head, tail)

    def _seeded(self, rows, las_plan, L) -> dict[str, np.ndarray]:
        m, hmax, d = las_plan.shape
        seeds = {"las": self._continue(las_plan[:, None], rows, L)[:, 0]}
        shifted = seeds["las"].copy()
        for i, r in enumerate(rows):
            prev = self._prev[int(r)]
            age = int(self.t[r] - self._plan_t[r])  # real steps since it was made (1 when replanning each step)
            if prev is not None and prev.shape[0] > age:
                ext = _extend_cyclic(prev[age:], L, self.horizon)
                shifted[i] = ext
        seeds["shifted"] = shifted
        if self.universal is not None:
            seeds["universal"] = self._universal_at(rows, L)
        return seeds

    def _random(self, rows, las_seed, L, n) -> np.ndarray:
        hs = self.h[rows]
        m, d = len(rows), self.action_dim
        per_step = self.effective_budget / self.horizon ** (1.0 / self.temporal_p)
        n_uni = n - 2 * (n // 3)
        n_const = n // 3
        n_noise = n // 3
        hmax = int(hs.max())
        # uniform directions in the current window's ball, the pattern continued into the tail
        g = self.rng.standard_normal((m, n_uni, hmax, d))
        norms = np.sqrt((g * g).sum((-1, -2), keepdims=True))
        radius = self.remaining[rows][:, None, None, None] * self.rng.random((m, n_uni, 1, 1)) ** (1.0 / (hmax * d))
        uni = self._continue(g / np.maximum(norms, 1e-300) * radius, rows, L)
        # constant directions at the per-step budget that fits every window
        dirs = uniform_sphere(m * n_const, d, self.spatial_p, self.rng).reshape(m, n_const, 1, d) * per_step
        const = np.broadcast_to(dirs, (m, n_const, L, d))
        # the LAS plan plus noise
        noisy = las_seed[:, None] + self.noise * per_step * self.rng.standard_normal((m, n_noise, L, d))
        return np.concatenate([uni, const, noisy], axis=1)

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
        if self.tail_value is not None and out.alive.any():
            live = out.alive
            t_end = np.repeat(self.t[rows], X.shape[1]).reshape(J.shape) + out.steps  # episode step
            V = self.tail_value
            J[live] += np.where(t_end[live] < V.shape[0], V[np.minimum(t_end[live], V.shape[0] - 1)], 0.0)
        elif value is not None and out.alive.any():
            live = out.alive
            t_end = np.repeat(self.t[rows], X.shape[1]).reshape(J.shape) + out.steps  # episode step
            J[live] += gamma ** out.steps[live] * value(out.final_obs[live], t_end[live])
        return J

    def _bootstrap_value(self, victim):
        """(V(obs, episode_steps) in env reward units or None, γ of the rollouts) — see ``value``."""
        if not self.bootstrap or self.tail_value is not None:
            return None, 1.0
        if self.value is None:
            return None, 1.0 if self.gamma is None else self.gamma
        if self.value == "critic":  # the victim's own critic: it reads what the agent says about itself
            fn, g = _critic(victim, self.value_scale, self.gamma)
            if fn is None:
                return None, 1.0
            return (lambda obs, _steps: fn(obs)), g
        g = self.gamma if self.gamma is not None else float(getattr(self.value, "gamma", 1.0))
        return self.value, g

    # -- replanning every k steps ---------------------------------------------------------------------------
    def _due(self, rows: np.ndarray, ahead: int = 0) -> np.ndarray:
        """Per row: whether the step ``ahead`` real steps from now plans anew (no plan yet, the plan ``k`` steps
        old, or its steps used up) rather than executing the stored plan."""
        due = np.ones(len(rows), dtype=bool)
        for i, r in enumerate(rows):
            prev = self._prev[int(r)]
            if prev is not None:
                age = int(self.t[r] - self._plan_t[r]) + ahead
                due[i] = age >= self.replan_every or age >= prev.shape[0]
        return due

    def _follow(self, rows: np.ndarray) -> np.ndarray:
        """The stored plans' δ's for this step (rows not due to replan), each checked against the window: the
        windows are refreshed as LAS does, and δ is projected onto the remaining budget of the current window
        (``step_counts["clipped"]`` counts the δ's that this changed by more than 1e-9; none while the
        bookkeeping and the plan agree: the plan's first h steps were projected under the window's remaining
        budget, and the steps of every later window, aligned with the windows, under B)."""
        self._refresh_windows(rows)
        planned = np.stack([self._prev[int(r)][int(self.t[r] - self._plan_t[r])] for r in rows])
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
        L, _block, _pos = self._layout(hs)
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
            has_prev = np.array([self._prev[int(r)] is not None and self._prev[int(r)].shape[0] >
                                 int(self.t[r] - self._plan_t[r]) for r in rows])
            warm = (has_prev[:, None, None, None], X[:, names.index("shifted")][:, None])
        for it in range(self.iterations - 1):
            elite = np.argsort(J, axis=1, kind="stable")[:, :n_elite]
            E = X[ii, elite]
            mean, std = E.mean(1, keepdims=True), E.std(1, keepdims=True)
            if warm is not None and it == 0:
                mean = np.where(warm[0], warm[1], mean)
            floor = 0.05 * self.noise * self.effective_budget / self.horizon ** (1.0 / self.temporal_p)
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
        for i, r in enumerate(rows):
            self._prev[int(r)] = chosen[i, :hs[i] + self.tail].copy()
        self._plan_t[rows] = self.t[rows]
        return chosen[:, 0]

    def config(self):
        return {**super().config(), "candidates": self.candidates, "iterations": self.iterations, "tail": self.tail,
                "elite_frac": self.elite_frac, "noise": self.noise, "bootstrap": self.bootstrap,
                "value": _value_config(self.value),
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


def _value_config(value):
    if value is None or isinstance(value, str):
        return value
    config = getattr(value, "config", None)
    return config() if callable(config) else type(value).__name__


def _tail_value(value) -> np.ndarray | None:
    if value is None:
        return None
    v = np.asarray(value, dtype=np.float64)
    if v.ndim != 1 or v.size < 1 or not np.isfinite(v).all():
        raise UserError(f"tail_value must be a finite 1-D array (return-to-go by episode step), got shape "
                         f"{v.shape}; build it with universal.universal_tail_value(reward_traces)")
    return v


def _pattern(universal) -> np.ndarray | None:
    if universal is None:
        return None
    pattern = getattr(universal, "pattern", universal)
    pattern = np.asarray(pattern, dtype=np.float64)
    if pattern.ndim == 1:
        pattern = pattern[None]
    if pattern.ndim != 2 or pattern.shape[0] < 1 or not np.isfinite(pattern).all():
        raise UserError(f"universal must be a finite (P, action_dim) array of δ's, got shape {pattern.shape}")
    return pattern


def _extend_cyclic(plan: np.ndarray, L: int, period: int) -> np.ndarray:
    """plan (n, d) -> (L, d): truncated, or continued with period ``period`` (x_k = x_{k − period})."""
    if plan.shape[0] >= L:
        return plan[:L].copy()
    out = np.zeros((L, plan.shape[1]))
    out[:plan.shape[0]] = plan
    for k in range(plan.shape[0], L):
        out[k] = out[k - period] if k >= period else 0.0
    return out
