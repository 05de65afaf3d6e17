"""Plan under PR-MDP and NR-MDP: at each step the adversary acts, it picks ā by looking ahead from an exact copy.

The takeover kinds' ``plan`` attack. Where the adversary acts (PR-MDP: on the steps its coin takes over; NR-MDP:
every step), each candidate ā of the universal search's set (``takeover.fixed_candidates``: the box's centre, each
actuator at either end, the corners) is executed on a copy of the env for this step, and the victim then acts for
``tail`` more steps (closed loop, ``robust_rl.envs.rollout.closed_loop``: in-process MuJoCo copies, forked env
servers otherwise); the ā whose rollout gives the victim the lowest return is executed (ties: the first). The
lookahead does not know the future coins: in the tail it samples its own, with probability α per step, from a
generator of its own (common to the candidates of a row, so they are compared on the same future), and executes
``universal`` there (the worst constant ā, ``kind_search.search_fixed_adversary``; None: no takeover in the tail).
Under NR-MDP every tail step mixes with ``universal``. So the plan is one step of policy improvement over the
universal adversary. The executed action is the kind's own (``PRMDPAttack`` / ``NRMDPAttack``: ā on a takeover
step, the mix under NR-MDP), exact in the env's dtype; the real coin stream is one draw per step, as under the
universal ā, so on the same seed both attacks see the same takeover steps.

Cost per acting step: ``len(candidates) · (tail + 1)`` virtual steps (Hopper: 15 · 201); PR-MDP acts on a fraction α
of the steps, NR-MDP on all of them.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from robust_rl.attacks.base import check_positive_int
from robust_rl.attacks.takeover import NRMDPAttack, PRMDPAttack, fixed_candidates, mix
from robust_rl.errors import UserError

__all__ = ["DEFAULT_TAKEOVER_TAIL", "PlanNRMDPAttack", "PlanPRMDPAttack", "PLAN_TAKEOVERS"]

DEFAULT_TAKEOVER_TAIL = 200
_PLAN_STREAM = 0x504C


class _Lookahead:
    """The lookahead shared by the two kinds: candidates, tail, and the rollouts that score them."""

    name = "plan"
    needs_simulators = True

    def _setup(self, tail: int, universal) -> None:
        self.tail = check_positive_int(tail, "tail")
        self.universal = None if universal is None else np.asarray(universal, dtype=np.float64).reshape(-1)
        self.virtual_steps = 0
        self._ctx: tuple[Any, Any] | None = None
        self._spec: tuple[Any, Any] | None = None

    def _on_reset(self) -> None:
        super()._on_reset()
        if self.universal is not None and self.universal.shape != (self.action_dim,):
            raise UserError(f"plan's universal ā has {self.universal.size} entries, the action space {self.action_dim}")
        # the lookahead's own coins: a child of each row's stream (the real coins stay one draw per step)
        self.plan_rngs = [np.random.default_rng(np.random.SeedSequence(
            [*np.atleast_1d(g.bit_generator.seed_seq.entropy).tolist(), r, _PLAN_STREAM]))
            for r, g in enumerate(self.rngs)]

    def _tail_weights(self, rows, length: int) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    def _perturb(self, victim, obs, actions, rows, sims):
        self._ctx = (victim, sims)
        return super()._perturb(victim, obs, actions, rows, sims)

    def _plan(self, obs, actions, agent, rows) -> np.ndarray:
        """ā (m, d) for the rows: the candidate whose rollout leaves the victim the lowest return."""
        from robust_rl.attacks.plan import _Policy
        from robust_rl.attacks.policy_spec import policy_spec
        from robust_rl.envs.rollout import closed_loop

        victim, sims = self._ctx
        envs = getattr(sims, "envs", None)
        if envs is None:
            raise UserError("the takeover plan attack needs in-process access to the envs (sims=EnvListSims(envs), "
                            "as evaluate() passes)")
        if self._spec is None or self._spec[0] is not victim:
            self._spec = (victim, policy_spec(victim, getattr(self, "deterministic", True)))
        policy = _Policy(victim, getattr(self, "deterministic", True), self._spec[1])
        cands = fixed_candidates(self.low, self.high)
        m, c, length, d = len(rows), len(cands), self.tail + 1, self.action_dim
        weights = np.zeros((m, c, length))
        targets = np.zeros((m, c, length, d))
        weights[:, :, 0], targets[:, :, 0] = self._first_weight, cands[None]
        if self.universal is not None:
            weights[:, :, 1:] = self._tail_weights(rows, length - 1)[:, None, :]
            targets[:, :, 1:] = self.universal
        out = closed_loop(envs, rows, np.zeros((m, c, length, d)), np.full(m, length), policy, obs=obs,
                          mix=(weights, targets))
        self.virtual_steps += int(out.steps.sum())
        return cands[np.argmin(out.returns, axis=1)]

    def config(self):
        u = None if self.universal is None else self.universal.tolist()
        return {**super().config(), "adversary": {"source": "plan", "tail": self.tail,
                                                   "candidates": "fixed_candidates", "universal": u}}


class PlanPRMDPAttack(_Lookahead, PRMDPAttack):
    """PR-MDP with ā chosen by lookahead on each takeover step (module doc); ``alpha``, ``tail``, ``seed``."""

    _first_weight = 1.0  # the takeover executes ā itself

    def __init__(self, *, alpha: float, tail: int = DEFAULT_TAKEOVER_TAIL, universal=None, start_step: int = 0,
                 seed: int | None = 0):
        super().__init__(alpha=alpha, adversary="uniform", start_step=start_step, seed=seed)
        self._setup(tail, universal)

    def _tail_weights(self, rows, length):
        return np.stack([(self.plan_rngs[r].random(length) < self.alpha).astype(np.float64) for r in rows])

    def _target(self, obs, actions, rows):
        take = np.array([self.rngs[r].random() for r in rows]) < self.alpha
        agent = self.clip(actions)
        out = np.array(actions, dtype=np.float64, copy=True)
        if take.any():
            idx = np.flatnonzero(take)
            abar = self._plan(np.asarray(obs)[idx], actions[idx], agent[idx], rows[idx])
            self.last_adversary[rows[idx]] = abar
            out[idx] = abar
        self.took[rows] = take
        self.takeovers[rows] += take
        return out


class PlanNRMDPAttack(_Lookahead, NRMDPAttack):
    """NR-MDP with ā chosen by lookahead at every step (module doc); ``alpha``, ``tail``, ``seed``."""

    def __init__(self, *, alpha: float, tail: int = DEFAULT_TAKEOVER_TAIL, universal=None, start_step: int = 0,
                 seed: int | None = 0):
        super().__init__(alpha=alpha, adversary="uniform", start_step=start_step, seed=seed)
        self._setup(tail, universal)

    @property
    def _first_weight(self) -> float:  # the mix (1 − α)·a + α·ā
        return self.alpha

    def _tail_weights(self, rows, length):
        return np.full((len(rows), length), self.alpha)

    def _target(self, obs, actions, rows):
        if self.alpha == 0.0:
            return actions
        agent = self.clip(actions)
        abar = self._plan(np.asarray(obs), actions, agent, rows)
        self.last_adversary[rows] = abar
        return mix(agent, abar, self.alpha)


PLAN_TAKEOVERS = {"pr-mdp": PlanPRMDPAttack, "nr-mdp": PlanNRMDPAttack}
"""The plan attack of each takeover kind."""
