"""``PopulationAttack``: a mixture of attacks, one member drawn per episode (ATLA-style training populations).

Each episode (row) draws one member with probability proportional to its weight (seeded, one draw per
episode start) and keeps it to the episode's end. The population's ``budget`` is the window budget B; each
member holds ``factor × B`` (1 for the windowed members — LAS, universal, learned — and the per-step cap rule
of the threat for per-step members, e.g. b = B / H^{1/p_t} for random), so every member fits the same
window budget whatever the schedule does to B.

Members can be added or replaced while episodes run (a refitted universal perturbation, a new adversary
snapshot). A row whose member is replaced mid-episode keeps the *replaced* instance until its episode ends
(its windows are aligned with the row's, and the budget guarantee is per aligned window); the new instance
serves the episodes that start after. (Before, such rows went idle, δ = 0, for the rest of their episode:
54% of the attacked steps of a 4-rollout LunarLander ATLA run, where the universal member is refitted every
phase.) A retired instance follows the population's budget like the members and is dropped once no row
uses it.
Composition counts (episodes started per member since the last ``take_counts``) feed ``adv/pop/*`` logs.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from robust_rl.attacks.base import Attack, check_budget
from robust_rl.attacks.projections import norm_order
from robust_rl.errors import UserError

IDLE = -1  # a row with no member (no member had positive weight at its episode start)
RETIRED = -2  # a row finishing its episode with a member instance that has since been replaced


class PopulationAttack(Attack):
    """Members drawn per episode by weight; every member projects and charges its own budget.

    ``members``: optional initial ``{name: (attack, weight, factor)}``. ``seed`` seeds the per-episode draws.
    """

    name = "population"

    def __init__(self, *, budget: float, horizon: int = 5, spatial_p=2, temporal_p=2, seed: int | None = 0,
                 members: dict[str, tuple[Attack, float, float]] | None = None):
        self._members: dict[str, list[Any]] = {}  # name -> [attack, weight, factor]
        self._retired: list[Attack | None] = []  # replaced instances still serving running episodes
        self._retired_factor: list[float] = []  # their budget factors, index for index
        super().__init__(budget=budget, spatial_p=spatial_p, seed=seed)
        self.horizon, self.temporal_p = int(horizon), norm_order(temporal_p)
        self.space = None
        self.assigned = np.zeros(0, dtype=np.int64)
        self.retired_of = np.zeros(0, dtype=np.int64)  # row -> index into self._retired (RETIRED rows only)
        self.names: list[str] = []
        self.counts: dict[str, int] = {}
        for key, (attack, weight, factor) in (members or {}).items():
            self.set_member(key, attack, weight=weight, factor=factor)

    # -- budget: the members follow the population's B ----------------------------------------------------------
    @property
    def budget(self) -> float:
        return self._budget

    @budget.setter
    def budget(self, value: float) -> None:
        self._budget = check_budget(value)
        for member in self._members.values():
            member[0].budget = member[2] * self._budget
        for attack, factor in zip(self._retired, self._retired_factor):
            if attack is not None:
                attack.budget = factor * self._budget

    @property
    def needs_simulators(self) -> bool:  # type: ignore[override]
        return any(m[0].needs_simulators and m[1] > 0 for m in self._members.values())

    # -- members ------------------------------------------------------------------------------------------------
    def set_member(self, key: str, attack: Attack, *, weight: float, factor: float = 1.0) -> None:
        """Add or replace member ``key`` (rows running the replaced instance keep it until their episode ends)."""
        if not float(weight) >= 0:
            raise UserError(f"population member {key!r}: weight must be >= 0, got {weight!r}")
        attack.budget = float(factor) * self._budget
        if self.space is not None:
            attack.reset(self.n_envs, self.space)
        if key in self._members:
            idx = self.names.index(key)
            running = np.nonzero(self.assigned == idx)[0]
            if running.size:
                old = self._members[key][0]
                self._retired.append(old)
                self._retired_factor.append(self._members[key][2])
                self.retired_of[running] = len(self._retired) - 1
                self.assigned[running] = RETIRED
        else:
            self.names.append(key)
            self.counts.setdefault(key, 0)
        self._members[key] = [attack, float(weight), float(factor)]

    def set_weight(self, key: str, weight: float) -> None:
        self._members[key][1] = float(weight)

    def member(self, key: str) -> Attack:
        return self._members[key][0]

    def weights(self) -> dict[str, float]:
        """The normalised sampling probabilities of the members (0 for all when none has weight)."""
        w = np.array([self._members[k][1] for k in self.names], dtype=np.float64)
        total = w.sum()
        return {k: float(v / total) if total > 0 else 0.0 for k, v in zip(self.names, w)}

    def take_counts(self) -> dict[str, int]:
        """Episodes started per member (and 'idle') since the last call."""
        out, self.counts = dict(self.counts), {k: 0 for k in self.counts}
        return out

    # -- episodes ---------------------------------------------------------------------------------------------
    def reset(self, n_envs: int, action_space) -> None:
        self.space = action_space
        self.n_envs = int(n_envs)
        self.assigned = np.full(self.n_envs, IDLE, dtype=np.int64)
        self.retired_of = np.full(self.n_envs, -1, dtype=np.int64)
        self._retired, self._retired_factor = [], []
        for attack, _w, _f in self._members.values():
            attack.reset(self.n_envs, action_space)
        super().reset(n_envs, action_space)

    def _on_episode_start(self, rows: np.ndarray) -> None:
        if rows.size == 0:
            return
        if self._retired:  # these rows leave their retired instance; drop the instances no row uses any more
            self.retired_of[rows] = -1
            self.assigned[rows] = IDLE  # redrawn below
            still = set(self.retired_of[self.assigned == RETIRED].tolist())
            self._retired = [a if i in still else None for i, a in enumerate(self._retired)] if still else []
            if not still:
                self._retired_factor = []
        p = np.array([self._members[k][1] for k in self.names], dtype=np.float64)
        if p.sum() <= 0:
            self.assigned[rows] = IDLE
            self.counts["idle"] = self.counts.get("idle", 0) + int(rows.size)
            return
        draw = self.rng.choice(len(self.names), size=rows.size, p=p / p.sum())
        self.assigned[rows] = draw
        for i, key in enumerate(self.names):
            mine = rows[draw == i]
            self.counts[key] = self.counts.get(key, 0) + int(mine.size)
            if mine.size:
                self._members[key][0].episode_start(mine)

    # -- the attack ---------------------------------------------------------------------------------------------
    def _perturb(self, victim, obs, actions, rows, sims):
        delta = np.zeros_like(actions)
        who = self.assigned[rows]
        for i in np.unique(who):
            if i == IDLE:
                continue
            sel = np.nonzero(who == i)[0]
            if i == RETIRED:
                old = self.retired_of[rows[sel]]
                for k in np.unique(old):
                    part = sel[old == k]
                    attack = self._retired[int(k)]
                    delta[part] = attack.perturb(victim, obs[part], actions[part], rows=rows[part], sims=sims)
                continue
            attack = self._members[self.names[i]][0]
            delta[sel] = attack.perturb(victim, obs[sel], actions[sel], rows=rows[sel], sims=sims)
        return delta

    def _cap(self, rows: np.ndarray) -> np.ndarray:
        return np.full(len(rows), 1e300)  # each member projected onto its own cap already (finite: no-op)

    def config(self) -> dict[str, Any]:
        return {**super().config(), "horizon": self.horizon,
                "members": {k: {"weight": m[1], "factor": m[2], **m[0].config()} for k, m in self._members.items()}}
