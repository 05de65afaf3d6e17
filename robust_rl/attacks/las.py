"""LAS — Look-ahead Action Space attack (Lee et al. 2020, Alg. 1), batched over episodes and look-ahead steps."""

from __future__ import annotations

import itertools
import os

import numpy as np

from robust_rl.attacks.base import Attack, check_positive_int
from robust_rl.attacks.budget import step_budget
from robust_rl.attacks.gradients import descend, set_gradient_options
from robust_rl.attacks.projections import norm_name, norm_order, project_mixed_ball_np
from robust_rl.attacks.sampling import uniform_ball
from robust_rl.errors import UserError


class LAS(Attack):
    """A budget B shared over windows of H steps, allocated by a receding-horizon look-ahead.

    At each real step t of a window (remaining budget B_rem, remaining horizon h):
      1. fork the real env (exact copy) and roll out h − 1 virtual steps with the victim's **nominal**
         actions (paper line 11; stops early if the virtual episode ends) -> states s_{t,0..h-1};
      2. at every virtual state, K unprojected gradient steps on the surrogate -> δ_{t,k} — all states of all
         episodes in one batch (the rollout does not depend on the δ's);
      3. allocate by the mixed-norm projection: n_k = ‖δ_{t,k}‖_{p_s}, v = P_{ℓ_{p_t}(B_rem)}(n),
         δ'_{t,k} = P_{ℓ_{p_s}(v_k)}(δ_{t,k}); execute δ'_{t,0};
      4. charge u = ‖δ'_{t,0}‖_{p_s}: p_t = 1: B_rem −= u; p_t = 2: B_rem = sqrt(B_rem² − u²); h −= 1.
    Windows start at the episode start and every H steps after; each window's sequence of spatial norms
    stays inside the ℓ_{p_t} ball of radius B.

    Norms: spatial p_s in {1, 2, inf}, temporal p_t in {1, 2}. Budget: B per window, env action units
    (``relative=True``: a fraction of the box's ℓ_{p_s} diameter). ``init_radius`` (default B / H) is the
    radius of the seeded random start of the gradient steps. Needs ``sims`` (see robust_rl.envs.virtual).

    ``warm_start`` (default False): the gradient search at window position j starts from the δ the last plan
    (after step 3's allocation) held for position j instead of a random point — within a window, the previous
    step's plan shifted by one; at a window's start, the previous window's plans. Positions with no such δ yet
    (the episode's first window) start as without it. ``warm_steps`` (default ``steps``): gradient
    steps of a search whose every start is warm. Off, no number changes.
    """

    name = "las"
    needs_simulators = True

    def __init__(self, *, budget: float, horizon: int = 5, spatial_p=2, temporal_p=2, steps: int = 25,
                 step_size: float = 3.0, tol: float = 1e-4, random_start: bool = True,
                 init_radius: float | None = None, grad_mode: str = "autograd", fd_eps: float = 1e-3,
                 warm_start: bool = False, warm_steps: int | None = None,
                 relative: bool = False, start_step: int = 0, seed: int | None = 0):
        super().__init__(budget=budget, spatial_p=spatial_p, relative=relative, start_step=start_step, seed=seed)
        self.horizon = check_positive_int(horizon, "horizon")
        self.temporal_p = norm_order(temporal_p)
        if self.temporal_p not in (1.0, 2.0):
            raise UserError(f"temporal norm must be l1 or l2, got {temporal_p!r}")
        set_gradient_options(self, steps=steps, step_size=step_size, tol=tol, random_start=random_start,
                             init_radius=init_radius, grad_mode=grad_mode, fd_eps=fd_eps)
        if not isinstance(warm_start, (bool, np.bool_)):
            raise UserError(f"warm_start must be True or False, got {warm_start!r}")
        self.warm_start = bool(warm_start)
        self.warm_steps = self.steps if warm_steps is None else check_positive_int(warm_steps, "warm_steps")
        self.deterministic = True
        self.virtual_steps = 0  # counted for cost reports
        self.last_plan: np.ndarray | None = None

    # -- windows -------------------------------------------------------------------------------------------
    def _on_reset(self) -> None:
        self.remaining = np.zeros(self.n_envs)
        self.h = np.zeros(self.n_envs, dtype=np.int64)
        if self.warm_start:  # the last plan's δ per window position, and whether there is one
            self._warm = np.zeros((self.n_envs, self.horizon, self.action_dim))
            self._warm_ok = np.zeros((self.n_envs, self.horizon), dtype=bool)

    def _on_episode_start(self, rows: np.ndarray) -> None:
        self.remaining[rows] = self.effective_budget
        self.h[rows] = self.horizon
        if self.warm_start:
            self._warm_ok[rows] = False

    def _refresh_windows(self, rows: np.ndarray) -> None:
        fresh = rows[self.h[rows] <= 0]
        self.remaining[fresh] = self.effective_budget
        self.h[fresh] = self.horizon

    def _cap(self, rows: np.ndarray) -> np.ndarray:
        return self.remaining[rows]

    def _charge(self, rows: np.ndarray, delta: np.ndarray) -> None:
        u = np.linalg.norm(delta, ord=self.spatial_p, axis=-1)
        if self.temporal_p == 1.0:
            self.remaining[rows] = np.maximum(0.0, self.remaining[rows] - u)
        else:
            self.remaining[rows] = np.sqrt(np.maximum(0.0, self.remaining[rows] ** 2 - u**2))
        self.h[rows] -= 1

    # -- look-ahead ------------------------------------------------------------------------------------------
    def _rollout(self, victim, sims, rows, obs, actions, hs):
        """Virtual states s_{t,0..h-1}, nominal actions and the victim's surrogate terms at each of them
        (one network pass per state: the pass that picks the nominal action also gives μ, σ or V, μ, P)."""
        m, hmax = len(rows), int(hs.max())
        states = np.zeros((m, hmax, *np.asarray(obs).shape[1:]), dtype=np.float64)
        acts = np.zeros((m, hmax, actions.shape[1]))
        valid = np.zeros((m, hmax), dtype=bool)
        states[:, 0], acts[:, 0], valid[:, 0] = obs, actions, True
        first = victim.params(obs)
        store = None if first is None else [np.zeros((m, hmax, *p.shape[1:])) for p in first]
        if store is not None:
            for field, value in zip(store, first):
                field[:, 0] = value
        need = np.nonzero(hs >= 2)[0]
        if need.size:
            served = self._served(victim, sims, rows[need], hs[need] - 1)  # None: step forked copies
            if served is None:
                sims.virtual_begin(rows[need])
            try:
                alive = need
                for k in range(1, hmax):
                    alive = alive[hs[alive] > k]
                    if alive.size == 0:
                        break
                    if served is None:
                        o, _r, term, trunc = sims.virtual_step(rows[alive], acts[alive, k - 1])
                    else:
                        o, term, trunc = _served_step(served, np.searchsorted(need, alive), k)
                    self.virtual_steps += alive.size
                    keep = ~(term | trunc)
                    alive, o = alive[keep], o[keep]
                    if alive.size == 0:
                        break
                    states[alive, k] = o
                    acts[alive, k], params = victim.act_and_params(o, deterministic=self.deterministic)
                    valid[alive, k] = True
                    if store is not None and params is not None:
                        for field, value in zip(store, params):
                            field[alive, k] = value
                    else:
                        store = None
            finally:
                if served is None:
                    sims.virtual_end(rows[need])
        params = None if store is None else tuple(field[valid] for field in store)
        return states, acts, valid, params

    def _spec(self, victim):
        """(the victim's numpy twin ``policy_spec`` or None, a token naming it for the env servers). The cache
        holds the victim itself (compared by identity while it is alive, never by a reusable ``id``)."""
        from robust_rl.attacks.policy_spec import policy_spec

        cache = getattr(self, "_spec_cache", None)
        if cache is None or cache[0] is not victim or cache[1] != self.deterministic:
            token = f"{os.getpid()}:{next(_SPEC_TOKENS)}"
            cache = self._spec_cache = (victim, self.deterministic, policy_spec(victim, self.deterministic), token)
        return cache[2], cache[3]

    def _served(self, victim, sims, rows, steps):
        """The nominal virtual rollouts run inside the rows' env servers (``EnvListSims.nominal_rollouts``: the
        look-ahead armed with the last real step, else one request per row), or None where that is not
        available. The server picks the nominal actions with the victim's numpy twin (``policy_spec``): the same
        actions bit for bit as the victim's one-row forward pass."""
        if not hasattr(sims, "nominal_rollouts"):
            return None
        spec, token = self._spec(victim)
        return None if spec is None else sims.nominal_rollouts(rows, steps, spec, token=token)

    def _arm(self, victim, sims, rows) -> None:
        """Ask the rows' env servers to run the next step's look-ahead with the next real step (one request per
        real step, ``EnvListSims.arm_lookahead``). After this step's charge a row has h − 1 steps left in its
        window, or a fresh window of H: the next look-ahead is that many steps minus one."""
        if not hasattr(sims, "arm_lookahead"):
            return
        spec, token = self._spec(victim)
        if spec is None:
            return
        h_next = self.h[rows] - 1
        h_next = np.where(h_next <= 0, self.horizon, h_next)
        h_then = np.where(h_next - 1 <= 0, self.horizon, h_next - 1)  # the window the step after that sees
        sims.arm_lookahead(rows, h_next - 1, spec, token, then=h_then >= 2)

    def _perturb(self, victim, obs, actions, rows, sims):
        self._refresh_windows(rows)
        hs = self.h[rows]
        states, acts, valid, params = self._rollout(victim, sims, rows, np.asarray(obs), actions, hs)
        flat_states = states[valid].astype(np.float32)
        a = acts[valid]
        start = a
        if self.random_start:
            if self.init_radius is not None:
                r0 = self.init_radius * self.scale
            elif self.budget * self.scale > self.max_budget:  # saturated: the box's window budget
                r0 = step_budget(self.max_budget, self.horizon, 1)
            else:
                r0 = step_budget(self.budget, self.horizon, 1) * self.scale  # B / H
            start = a + r0 * uniform_ball(a.shape[0], a.shape[1], self.spatial_p, self.rng)
        steps = self.steps
        if self.warm_start:
            ri, ki = np.nonzero(valid)
            pos = self.horizon - hs[ri] + ki  # window position of each searched state
            ok = self._warm_ok[rows[ri], pos]
            start = np.where(ok[:, None], a + self._warm[rows[ri], pos], start)
            if ok.all():
                steps = self.warm_steps
        f, grad = self._objective(victim, flat_states, params)
        final, _ = descend(f, start, steps=steps, step_size=self.step_size, mode=self.grad_mode, tol=self.tol,
                           fd_eps=self.fd_eps, rng=self.rng, grad_np=grad)
        plan = np.zeros((*valid.shape, a.shape[1]))
        plan[valid] = final - a
        plan = project_mixed_ball_np(plan, self.remaining[rows], self.spatial_p, self.temporal_p)
        if self.warm_start:
            self._warm[rows[ri], pos] = plan[ri, ki]
            self._warm_ok[rows[ri], pos] = True
        self.last_plan = plan
        self._arm(victim, sims, rows)
        return plan[:, 0]

    def config(self):
        return {**super().config(), "horizon": self.horizon, "temporal": norm_name(self.temporal_p),
                "steps": self.steps, "step_size": self.step_size, "tol": self.tol,
                "random_start": self.random_start, "grad_mode": self.grad_mode,
                **({"warm_start": True, "warm_steps": self.warm_steps} if self.warm_start else {})}


_SPEC_TOKENS = itertools.count()


def _served_step(served, positions, k):
    """(obs, terminated, truncated) after virtual step k of the served rollouts at these positions."""
    obs = np.stack([np.asarray(served[p][0][k - 1]) for p in positions])
    done = np.array([bool(served[p][2]) and len(served[p][0]) == k for p in positions])
    return obs, done, np.zeros_like(done)
