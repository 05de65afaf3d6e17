"""The learned fault: a trained trigger decides, from the state, *when* a fault strikes; its folder, read without
unpickling.

The universal fault (``robust_rl.eval.kind_search.search_faults``) is the worst fixed (actuator set, onset) of a
small grid. ``TriggeredFault`` keeps the fault and its actuators but lets a policy choose the onset online: at
each step of a row that has no fault yet, the trigger sees ``fault_observation(s_t, clip(a_t), t)`` (the raw env
observation, the agent's action as the env would execute it, and t / ``TIME_SCALE``) and the fault starts at the
first step where its output is above 0 (or at the step ``latest``, if it has not fired by then), for the rest of
the episode. A row it never fires on (with no ``latest``) runs clean.

``robust_rl.train.fault_adversary`` trains the trigger (PPO against the frozen victim, reward minus the victim's)
and writes a folder of the ā adversary's layout: ``adversary.zip`` (only ``policy.pth`` is read, with
``torch.load(weights_only=True)``), ``obs_norm.npz`` (``np.load(allow_pickle=False)``) and ``card.json`` (kind
``robust_rl.fault_adversary``: the env, the victim, the fault, its severity and actuators).
``load_fault_trigger(folder)`` returns the trigger, a numpy forward pass over the actor's weights.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from robust_rl.attacks.faults import FaultAttack, _check_step
from robust_rl.attacks.learned import _actor_layers, read_card
from robust_rl.attacks.takeover_learned import TakeoverPolicy, _statistics, _weights
from robust_rl.errors import UserError, short

__all__ = ["CARD_KIND", "OBS_FEATURES", "TIME_SCALE", "FaultTrigger", "TriggeredFault", "fault_observation",
           "load_fault_trigger", "read_fault_card"]

CARD_KIND = "robust_rl.fault_adversary"
OBS_FEATURES = ("env_obs", "agent_action_clipped", "step_over_1000")
TIME_SCALE = 1000.0
_NEVER = np.iinfo(np.int64).max


def fault_observation(obs: np.ndarray, actions: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The trigger's observation rows (m, obs_dim + d + 1), float32: obs (m, ...) raw env observations, actions
    (m, d) the agent's clipped actions (env units), then the episode step t / ``TIME_SCALE``."""
    obs = np.asarray(obs)
    m = obs.shape[0]
    o, a = obs.reshape(m, -1), np.asarray(actions).reshape(m, -1)
    x = np.empty((m, o.shape[1] + a.shape[1] + 1), dtype=np.float32)
    x[:, : o.shape[1]], x[:, o.shape[1]:-1] = o, a
    x[:, -1] = np.broadcast_to(np.asarray(t, dtype=np.float64) / TIME_SCALE, (m,))
    return x


class TriggeredFault(FaultAttack):
    """A ``FaultAttack`` whose onset is chosen online per row: the first step where ``trigger(obs, actions, t)``
    (rows (m, ...), the agent's clipped actions (m, d), steps (m,)) returns a value above 0 (module doc), or
    ``latest`` if it has not fired by then (None: no such step; the trainer sets the universal fault's onset, so
    an untrained trigger is the universal fault and training can only bring the onset forward).
    The other arguments are ``FaultAttack``'s, without ``onset``; ``from_budget`` builds one by severity.
    ``onsets``: each row's onset in its current episode (−1: not yet)."""

    name = "learned"

    def __init__(self, *, trigger=None, latest: int | None = None, onset: int = 0, **fault):
        super().__init__(onset=0, **fault)
        self.trigger = trigger
        self.latest = None if latest is None else _check_step(latest, "latest")

    def _on_reset(self) -> None:
        super()._on_reset()
        if self.trigger is None:
            raise UserError("TriggeredFault needs trigger=callable(obs, actions, t) -> (m,) values (fire above 0); "
                            "e.g. load_fault_trigger(folder)")
        self.onsets = np.full(self.n_envs, -1, dtype=np.int64)

    def _on_episode_start(self, rows):
        super()._on_episode_start(rows)
        self.onsets[rows] = -1

    def _row_onsets(self, obs, agent, rows, t) -> np.ndarray:
        wait = self.onsets[rows] < 0
        if wait.any():
            idx = np.flatnonzero(wait)
            fire = np.asarray(self.trigger(np.asarray(obs)[idx], agent[idx], t[idx]), dtype=np.float64).reshape(-1)
            if fire.shape != (idx.size,) or not np.isfinite(fire).all():
                raise UserError(f"the fault trigger returned {short(fire)} for {idx.size} rows; it must return one "
                                "finite number per row (fire above 0)")
            go = fire > 0
            if self.latest is not None:
                go |= t[idx] >= self.latest
            hit = idx[go]
            self.onsets[rows[hit]] = t[hit]
        on = self.onsets[rows]
        return np.where(on < 0, _NEVER, on)

    def config(self):
        out = super().config()
        out.pop("onset", None)
        out["onset"] = "learned trigger"
        out["latest"] = self.latest
        source = getattr(self.trigger, "config", None)
        if callable(source):
            out["trigger"] = source()
        return out


class FaultTrigger(TakeoverPolicy):
    """``trigger(obs, actions, t) -> (m,)``: the saved actor's mean for the raw observations, the agent's clipped
    actions and the steps (``TriggeredFault`` fires the fault where it is above 0)."""

    __name__ = "fault_trigger"

    def __call__(self, obs: np.ndarray, actions: np.ndarray, t: np.ndarray) -> np.ndarray:
        return self.forward(fault_observation(obs, actions, t))[:, 0]

    def config(self) -> dict[str, Any]:
        fault = self.card.get("fault") or {}
        return {"adversary": self.source, "fault": fault.get("fault"), "budget": fault.get("budget"),
                "adversary_victim_sha256": self.card.get("victim", {}).get("sha256")}


def read_fault_card(path: str | Path) -> tuple[Path, dict[str, Any]]:
    """(adversary.zip path, card) of a fault adversary folder (or its zip); a one-line UserError otherwise."""
    return read_card(path, kind=CARD_KIND, what="fault-adversary", made_by="the fault trainer "
                     "(robust_rl.train.fault_adversary)", hint="; a δ or ā adversary's folder does not trigger faults")


def load_fault_trigger(path: str | Path, *, fault: str | None = None, budget: float | None = None,
                       env_id: str | None = None) -> FaultTrigger:
    """The trigger of the folder ``path`` (module doc). ``fault``, ``budget`` and ``env_id``, when given, must be
    what it was trained for; a one-line UserError otherwise."""
    zip_path, card = read_fault_card(path)
    trained = card.get("fault") or {}
    for key, want in (("fault", fault), ("budget", budget)):
        if want is not None and trained.get(key) != want:
            raise UserError(f"fault adversary {short(str(path))} was trained for {key} {trained.get(key)!r}, not "
                            f"{want!r}; train one for {key} {want!r}")
    if env_id is not None and card.get("env_id") != env_id:
        raise UserError(f"fault adversary {short(str(path))} was trained on {card.get('env_id')!r}, not {env_id!r}; "
                        f"train one for {env_id}")
    activation = str((card.get("policy") or {}).get("activation", "tanh")).lower()
    trigger = FaultTrigger(layers=_actor_layers(_weights(zip_path)), norm=_statistics(zip_path),
                           activation=activation, alpha=0.0, card=card, source=str(path))
    if trigger.layers[-1][0].shape[1] != 1:
        raise UserError(f"fault adversary {short(str(path))} has {trigger.layers[-1][0].shape[1]} outputs; a trigger "
                        "has one: retrain it with robust_rl.train.fault_adversary")
    return trigger
