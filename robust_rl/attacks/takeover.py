"""Tessler et al. (ICML 2019), action robust RL: the PR-MDP (probabilistic takeover) and the NR-MDP (mixing).

- **PR-MDP** (``PRMDPAttack``): at each step, with probability α, the adversary's action ā replaces the
  agent's: executed = ā with probability α, else a. As a δ: ā − a on takeover steps, 0 otherwise. The coin is
  drawn per step from the row's own seeded generator (``executed.row_generators`` of the attack's seed; an
  independent episode's from its (attack seed, episode seed), see ``_row_streams``).
- **NR-MDP** (``NRMDPAttack``): executed = (1 − α)·a + α·ā at every step (δ = α(ā − a)).

Naming: one widely used suite's wrapper named after the "PR-MDP" in fact computes the NR-MDP mix
(1 − α)·a + α·ā at every step. Here each kind has its own class under its own name: ``PRMDPAttack`` is the
random takeover, ``NRMDPAttack`` the mix.

Units: a, ā and the executed action are in env units; the agent's a enters as the env would execute it,
clip(a, low, high). ``budget`` = α ∈ [0, 1]. The executed action is exact in the env's dtype (see
``robust_rl.attacks.executed``): ā itself on takeover steps, a itself otherwise, the mix formula under NR.

The adversary's ā comes from a pluggable source (``as_adversary``):

- ``"uniform"`` (``UniformAdversary``): ā uniform in the action box, drawn from the row's generator;
- an array (``FixedAdversary``): a fixed pattern (P, d) or (d,) of ā's in the box, cycled by episode step
  (the universal kind: a state-independent ā);
- a callable ``policy(obs (m, ...), actions (m, d)) -> ā (m, d)`` (``PolicyAdversary``): a trained
  adversary; ``units="unit"`` maps outputs in [−1, 1] onto the box (SB3's squashed convention). Outputs are
  clipped to the box.
- any ``AdversarySource`` subclass.

A trained ā policy saved as a folder is read by ``robust_rl.attacks.takeover_learned`` (without unpickling) into
such a callable; ``robust_rl.train.takeover_adversary`` trains one.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any

import numpy as np

from robust_rl.attacks.executed import TargetAttack, check_fraction, row_generators
from robust_rl.errors import UserError, short


class AdversarySource(ABC):
    """Where ā comes from. ``bind(low, high)`` once per ``reset``; ``act`` per step for the attacked rows."""

    name = "source"

    def bind(self, low: np.ndarray, high: np.ndarray) -> None:
        self.low, self.high = low, high

    @abstractmethod
    def act(self, obs: np.ndarray, actions: np.ndarray, t: np.ndarray, rngs: list) -> np.ndarray:
        """ā (m, d) in env units for observations ``obs``, the agent's clipped actions ``actions``, episode steps
        ``t`` (m,) and the rows' generators ``rngs`` (m,)."""

    def config(self) -> dict[str, Any]:
        return {"source": self.name}


class UniformAdversary(AdversarySource):
    """ā ~ U(low, high) per step, from each row's own generator."""

    name = "uniform"

    def act(self, obs, actions, t, rngs):
        return np.stack([g.uniform(self.low, self.high) for g in rngs]) if rngs else np.zeros_like(actions)


class FixedAdversary(AdversarySource):
    """A fixed ā pattern (P, d), ā_t = pattern[t mod P] (t: the episode step): the universal kind."""

    name = "fixed"

    def __init__(self, pattern: Any):
        p = np.asarray(pattern, dtype=np.float64)
        p = p[None, :] if p.ndim == 1 else p
        if p.ndim != 2 or p.shape[0] < 1 or p.shape[1] < 1 or not np.isfinite(p).all():
            raise UserError(f"fixed adversary pattern must be finite with shape (P, d) or (d,), got {short(pattern)}")
        self.pattern = p

    def bind(self, low, high):
        super().bind(low, high)
        if self.pattern.shape[1] != low.size:
            raise UserError(f"fixed adversary pattern has {self.pattern.shape[1]} action dimensions, the env has "
                            f"{low.size}; give one ā per actuator")
        if (self.pattern < low).any() or (self.pattern > high).any():
            raise UserError(f"fixed adversary pattern leaves the action box [{low.tolist()}, {high.tolist()}]; "
                            "give actions inside it")

    def act(self, obs, actions, t, rngs):
        return self.pattern[np.asarray(t) % self.pattern.shape[0]]

    def config(self):
        return {"source": self.name, "pattern": self.pattern.tolist()}


class PolicyAdversary(AdversarySource):
    """ā = clip(policy(obs, actions)) — the hook for a learned adversary. ``units``: ``"env"`` (outputs in env
    units) or ``"unit"`` (outputs u in [−1, 1] mapped to low + (u + 1)(high − low)/2)."""

    name = "policy"

    def __init__(self, policy: Callable[[np.ndarray, np.ndarray], Any], *, units: str = "env"):
        if not callable(policy):
            raise UserError(f"policy adversary must be callable as policy(obs, actions), got {short(policy)}")
        if units not in ("env", "unit"):
            raise UserError(f"units must be 'env' or 'unit', got {units!r}")
        self.policy, self.units = policy, units

    def act(self, obs, actions, t, rngs):
        out = np.asarray(self.policy(obs, actions), dtype=np.float64).reshape(actions.shape)
        if self.units == "unit":
            out = self.low + (np.clip(out, -1.0, 1.0) + 1.0) * 0.5 * (self.high - self.low)
        return np.clip(out, self.low, self.high)

    def config(self):
        out = {"source": self.name, "units": self.units,
               "policy": getattr(self.policy, "__name__", type(self.policy).__name__)}
        describe = getattr(self.policy, "config", None)  # a loaded adversary says what it is (its folder, α)
        return {**out, "policy_config": describe()} if callable(describe) else out


def as_adversary(spec: Any) -> AdversarySource:
    """``"uniform"``, an ``AdversarySource``, a callable (``PolicyAdversary``) or an array (``FixedAdversary``)."""
    if isinstance(spec, AdversarySource):
        return spec
    if isinstance(spec, str):
        if spec == "uniform":
            return UniformAdversary()
        raise UserError(f"unknown adversary {spec!r}; use 'uniform', a fixed ā pattern or a policy callable")
    if callable(spec):
        return PolicyAdversary(spec)
    return FixedAdversary(spec)


def _row_streams(rng: np.random.Generator, seed: int | None, rows: int) -> list[np.random.Generator]:
    """The rows' generators, ``default_rng(SeedSequence([*entropy, row]))`` with the entropy of the attack's own
    generator's seed: for ``default_rng(seed)`` (an attack as built) exactly ``row_generators(seed, rows)``, and for
    an independent episode, whose generator ``robust_rl.eval.worst_case.run_independent`` re-seeds from (attack seed,
    episode seed), coins and uniform ā's of that episode's own (not the same sequence on every episode seed)."""
    seq = getattr(rng.bit_generator, "seed_seq", None)
    entropy = getattr(seq, "entropy", None)
    if entropy is None:
        return row_generators(seed, rows)
    base = [int(x) for x in entropy] if isinstance(entropy, list | tuple | np.ndarray) else [int(entropy)]
    return [np.random.default_rng(np.random.SeedSequence([*base, r])) for r in range(int(rows))]


class _Takeover(TargetAttack):
    """Shared by the two kinds: α (the budget), the ā source bound to the box at reset, ā for the rows now."""

    def __init__(self, *, alpha: float, adversary: Any = "uniform", start_step: int = 0, seed: int | None = 0):
        super().__init__(budget=check_fraction(alpha, "alpha"), start_step=start_step, seed=seed)
        self.adversary = as_adversary(adversary)

    @property
    def alpha(self) -> float:
        return self.budget

    def _on_reset(self) -> None:
        super()._on_reset()
        self.rngs = _row_streams(self.rng, self.seed, self.n_envs)
        self.adversary.bind(self.low, self.high)
        self.last_adversary = np.full((self.n_envs, self.action_dim), np.nan)

    def config(self):
        return {**super().config(), "alpha": self.alpha, "adversary": self.adversary.config(),
                **({"fit": self.fit} if getattr(self, "fit", None) else {})}

    def _abar(self, obs, agent, rows) -> np.ndarray:
        abar = np.asarray(self.adversary.act(obs, agent, self.t[rows], [self.rngs[r] for r in rows]),
                          dtype=np.float64)
        if abar.shape != agent.shape:
            raise UserError(f"adversary returned ā of shape {abar.shape}, expected {agent.shape}")
        self.last_adversary[rows] = abar
        return abar


class PRMDPAttack(_Takeover):
    """PR-MDP (probabilistic robust): with probability α per step, ā replaces a (see the module doc).

    ``alpha`` = α ∈ [0, 1] (also ``budget``); ``adversary``: the ā source (``as_adversary``); the coin and a
    uniform ā come from the row's generator (coin first, then ā, every step). ``self.took`` (n_envs,) marks
    the rows taken over at their last step; ``self.takeovers`` counts takeover steps per row this episode."""

    name = "pr-mdp"

    def _on_reset(self) -> None:
        super()._on_reset()
        self.took = np.zeros(self.n_envs, dtype=bool)
        self.takeovers = np.zeros(self.n_envs, dtype=np.int64)

    def _on_episode_start(self, rows):
        self.took[rows] = False
        self.takeovers[rows] = 0

    def _target(self, obs, actions, rows):
        coin = np.array([self.rngs[r].random() for r in rows])
        take = coin < self.alpha
        agent = self.clip(actions)
        abar = self._abar(obs, agent, rows)
        self.took[rows] = take
        self.takeovers[rows] += take
        return np.where(take[:, None], abar, actions)  # not taken: a itself (δ = 0)


class NRMDPAttack(_Takeover):
    """NR-MDP (noisy robust): executed = (1 − α)·clip(a) + α·ā at every step (see the module doc).

    ``alpha`` = α ∈ [0, 1] (also ``budget``); ``adversary``: the ā source (``as_adversary``). α = 0 executes
    a itself (δ = 0)."""

    name = "nr-mdp"

    def _target(self, obs, actions, rows):
        agent = self.clip(actions)
        abar = self._abar(obs, agent, rows)
        if self.alpha == 0.0:
            return actions
        return mix(agent, abar, self.alpha)


TAKEOVERS = {"pr-mdp": PRMDPAttack, "nr-mdp": NRMDPAttack}
"""The attack class of each takeover kind (a threat file's ``kind:``)."""


def mix(agent: np.ndarray, abar: np.ndarray, alpha: float) -> np.ndarray:
    """The NR-MDP executed action (1 − α)·a + α·ā, in float64 (the formula the tests hold the env's action to)."""
    return (1.0 - alpha) * np.asarray(agent, dtype=np.float64) + alpha * np.asarray(abar, dtype=np.float64)


def fixed_candidates(low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """The constant ā's a universal search tries: the box's centre, each actuator at either end with the others
    centred (2d), and the box's corners (2^d, for d ≤ 6)."""
    low, high = np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64)
    d, mid = low.size, (low + high) / 2
    out = [mid]
    for i in range(d):
        for end in (low, high):
            a = mid.copy()
            a[i] = end[i]
            out.append(a)
    if d <= 6:
        bits = (np.arange(2**d)[:, None] >> np.arange(d)[None, :]) & 1
        out.extend(np.where(bits == 1, high, low))
    return np.stack(out)
