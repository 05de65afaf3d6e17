"""Actuator faults (real-world RL suites): stuck, dropped, delayed and weakened actuators, as executed actions.

From the fault's ``onset`` (an episode step) on, the faulty actuators (``actuators``: indices, None = all)
execute, instead of the agent's command a_t (taken as the env executes it, clip(a_t, low, high)):

- ``stuck``: the last command executed before the onset, clip(a_{onset−1}), held to the episode's end
  (onset 0: the no-op);
- ``drop``: the no-op (``noop``: a vector in the box; default 0 clipped into the box);
- ``delay``: the agent's command from k steps earlier, clip(a_{t−k}); the first k steps of the episode
  execute the no-op (the buffer starts empty at every episode start, whatever the onset);
- ``gain``: g · clip(a_t) with a per-actuator factor g ∈ [0, 1) (``gain``: a number or one per faulty
  actuator), clipped into the box.

The other actuators, and every actuator before the onset, execute a_t itself (δ = 0). All of it runs as a
``TargetAttack`` (``robust_rl.attacks.executed``), so ``evaluate`` and the wrapper apply it unchanged.

Severity (``budget``, the scalar a threat file's grid lists): stuck and drop, the number of faulty
actuators; delay, k; gain, the lost gain 1 − min(g). ``FaultAttack.from_budget`` maps a grid value back to
the fault. The universal fault, the worst fixed choice of which actuators fail and when over a small grid
(actuator sets × onsets), is ``robust_rl.eval.kind_search.search_faults``.
"""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np

from robust_rl.attacks.base import check_positive_int
from robust_rl.attacks.executed import TargetAttack, check_actuators, check_fraction
from robust_rl.errors import UserError, short

FAULTS = ("stuck", "drop", "delay", "gain")


def _check_step(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or int(value) < 0:
        raise UserError(f"{name} must be an integer >= 0 (an episode step), got {value!r}")
    return int(value)


class FaultAttack(TargetAttack):
    """One actuator fault (see the module doc): ``fault`` in stuck, drop, delay, gain.

    ``actuators``: faulty actuator indices (None: all); ``onset``: first faulty episode step; ``k``: the
    delay in steps (delay only); ``gain``: g, a number or one per faulty actuator, in [0, 1) (gain only);
    ``noop``: the no-op command (d,) in the box (default zeros clipped into the box). ``budget`` is the
    severity (module doc), set at ``reset`` for stuck/drop with ``actuators=None`` (then d)."""

    name = "fault"

    def __init__(self, *, fault: str, actuators: Any = None, onset: int = 0, k: int = 1, gain: Any = 0.5,
                 noop: Any = None, seed: int | None = 0):
        if fault not in FAULTS:
            raise UserError(f"unknown fault {fault!r}; use one of {', '.join(FAULTS)}")
        self.fault = fault
        self.onset = _check_step(onset, "onset")
        try:
            self.k = check_positive_int(k, "k")
        except UserError as exc:
            raise UserError(str(exc)) from None
        g = np.atleast_1d(np.asarray(gain, dtype=np.float64)) if not isinstance(gain, bool) else None
        if g is None or g.ndim != 1 or not g.size:
            raise UserError(f"gain must be a number or a list of numbers in [0, 1), got {gain!r}")
        self.gain = np.array([check_fraction(v, "gain", open_top=True) for v in g])
        self.actuators_arg = actuators
        self.noop_arg = None if noop is None else np.asarray(noop, dtype=np.float64)
        if isinstance(actuators, (list, tuple)) and not actuators:
            raise UserError("actuators is empty; give at least one index, or None for all")
        count = None if actuators is None else len(np.atleast_1d(actuators))
        severity = {"stuck": count or 0, "drop": count or 0, "delay": self.k, "gain": 1.0 - float(self.gain.min())}
        super().__init__(budget=severity[fault], seed=seed)
        self.fit: dict[str, Any] = {}  # the search record, when search_faults chose this fault

    @classmethod
    def from_budget(cls, *, fault: str, budget: float, actuators: Any = None, onset: int = 0, noop: Any = None,
                    seed: int | None = 0) -> FaultAttack:
        """The fault of severity ``budget`` (a threat file's grid value): stuck/drop, ``budget`` actuators
        (``actuators`` must name that many, or be None for all); delay, k = budget; gain, g = 1 − budget."""
        if fault in ("stuck", "drop"):
            n = len(np.atleast_1d(actuators)) if actuators is not None else None
            if n is not None and n != budget:
                raise UserError(f"{fault} severity {budget!r} is the number of faulty actuators, but {n} are named")
            return cls(fault=fault, actuators=actuators, onset=onset, noop=noop, seed=seed)
        if fault == "delay":
            if float(budget) != int(budget):
                raise UserError(f"delay severity is k, an integer number of steps, got {budget!r}")
            return cls(fault=fault, actuators=actuators, onset=onset, k=int(budget), noop=noop, seed=seed)
        if fault == "gain":
            return cls(fault=fault, actuators=actuators, onset=onset,
                       gain=1.0 - check_fraction(budget, "gain loss"), noop=noop, seed=seed)
        raise UserError(f"unknown fault {fault!r}; use one of {', '.join(FAULTS)}")

    def _on_reset(self) -> None:
        super()._on_reset()
        d, who = self.action_dim, f"{self.fault} fault"
        self.actuators = check_actuators(self.actuators_arg, d, who)
        if self.actuators_arg is None and self.fault in ("stuck", "drop"):
            self.budget = float(d)
        self.mask = np.zeros(d, dtype=bool)
        self.mask[self.actuators] = True
        if self.gain.size not in (1, self.actuators.size):
            raise UserError(f"{who}: gain has {self.gain.size} values for {self.actuators.size} faulty actuators; "
                            "give one number or one per actuator")
        self.factor = np.ones(d)
        self.factor[self.actuators] = self.gain
        if self.noop_arg is None:
            self.noop = np.clip(np.zeros(d), self.low, self.high)
        else:
            if self.noop_arg.shape != (d,) or (self.noop_arg < self.low).any() or (self.noop_arg > self.high).any():
                raise UserError(f"{who}: noop must be {d} numbers inside the action box, got {short(self.noop_arg)}")
            self.noop = self.noop_arg.copy()
        self.held = np.tile(self.noop, (self.n_envs, 1))
        self.previous = np.tile(self.noop, (self.n_envs, 1))  # each row's last executed command (stuck holds it)
        self.history = np.zeros((self.n_envs, self.k, d))

    def _on_episode_start(self, rows):
        self.held[rows] = self.noop
        self.previous[rows] = self.noop
        self.history[rows] = 0.0

    def _row_onsets(self, obs, agent, rows, t) -> np.ndarray:
        """Each row's onset step (``TriggeredFault`` decides them online); here the fixed ``onset``."""
        return np.full(t.shape, self.onset, dtype=np.int64)

    def _target(self, obs, actions, rows):
        t = self.t[rows]
        agent = self.clip(actions)
        onset = self._row_onsets(obs, agent, rows, t)
        if self.fault == "stuck":
            arm = t == onset  # from the onset on, the last command before it is held
            if arm.any():
                self.held[rows[arm]] = self.previous[rows[arm]]
            self.previous[rows] = agent
            faulty = self.held[rows]
        elif self.fault == "drop":
            faulty = np.broadcast_to(self.noop, actions.shape)
        elif self.fault == "gain":
            faulty = self.factor * agent
        else:  # delay: read slot t mod k (written k steps ago), then store this step's command there
            slot = t % self.k
            faulty = np.where((t >= self.k)[:, None], self.history[rows, slot], self.noop)
            self.history[rows, slot] = agent
        on = (t >= onset)[:, None] & self.mask[None, :]
        return np.where(on, faulty, actions)

    def config(self):
        out = {**super().config(), "fault": self.fault, "actuators": getattr(self, "actuators", None),
               "onset": self.onset}
        out["actuators"] = None if out["actuators"] is None else [int(i) for i in out["actuators"]]
        if self.fault == "delay":
            out["k"] = self.k
        if self.fault == "gain":
            out["gain"] = self.gain.tolist()
        if self.noop_arg is not None:
            out["noop"] = self.noop_arg.tolist()
        if self.fit:
            out["fit"] = self.fit
        return out


def fault_grid(fault: str, budget: float, d: int, onsets, actuator_sets=None) -> list[tuple[tuple[int, ...], int]]:
    """The candidates (actuator set, onset) of a universal fault search. Default actuator sets: stuck and drop,
    every set of ``budget`` actuators; gain, every single actuator; delay, all actuators together."""
    ons = [_check_step(o, "onset") for o in (onsets if isinstance(onsets, (list, tuple, np.ndarray)) else [onsets])]
    if not ons:
        raise UserError("onsets is empty; give at least one episode step")
    if actuator_sets is None:
        if fault in ("stuck", "drop"):
            n = int(budget)
            if n != budget or not 1 <= n <= d:
                raise UserError(f"{fault} severity must be a number of actuators in 1..{d}, got {budget!r}")
            actuator_sets = list(itertools.combinations(range(d), n))
        elif fault == "gain":
            actuator_sets = [(i,) for i in range(d)]
        else:
            actuator_sets = [tuple(range(d))]
    sets = [tuple(int(i) for i in check_actuators(list(s), d, f"{fault} search")) for s in actuator_sets]
    return [(s, o) for s in sets for o in ons]
