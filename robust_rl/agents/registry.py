"""Algorithm names -> SB3 classes. ``ddqn`` (alias ``naf``) is robust_rl's NAF double-Q learner.

``canonical_algo(name)`` knows the six every part of robust_rl handles (training, the safe loader, the
leaderboard); ``canonical_algo(name, contrib=True)`` adds the sb3-contrib algorithms that ``load_agent`` attacks
(TQC, TRPO, CrossQ) and refuses, in one line saying why, those this victim interface cannot attack."""

from __future__ import annotations

import importlib

from robust_rl.errors import UserError, short

_ALGOS = {
    "ppo": ("stable_baselines3", "PPO"),
    "a2c": ("stable_baselines3", "A2C"),
    "sac": ("stable_baselines3", "SAC"),
    "td3": ("stable_baselines3", "TD3"),
    "ddpg": ("stable_baselines3", "DDPG"),
    "ddqn": ("robust_rl.algos.naf", "NAF"),
}
#: sb3-contrib algorithms ``load_agent`` attacks: TQC (quantile critics: the surrogate is their mean), TRPO (a
#: Gaussian actor-critic policy, as PPO's), CrossQ (SAC-like twin critics with batch renormalisation, frozen).
CONTRIB_ALGOS = {
    "tqc": ("sb3_contrib", "TQC"),
    "trpo": ("sb3_contrib", "TRPO"),
    "crossq": ("sb3_contrib", "CrossQ"),
}
ALIASES = {"naf": "ddqn"}
ALGO_NAMES = sorted([*_ALGOS, *ALIASES])
CONTRIB_NAMES = sorted(CONTRIB_ALGOS)
_MEMORY = ("its policy keeps an LSTM state from step to step, and this victim interface attacks policies whose "
           "action depends on the current observation alone; attack a feed-forward PPO, SAC or TQC agent")
_DISCRETE = "it acts in a discrete action space, and action-space attacks need continuous (Box) actions"
#: Algorithms that cannot be attacked here, by every name they go by, and why.
REFUSED = {"recurrentppo": f"RecurrentPPO: {_MEMORY}", "ppo_lstm": f"RecurrentPPO: {_MEMORY}",
           "ars": "ARS: its linear policy has no critic nor action density for the attacks' surrogate (the "
                  "gradient attacks need one); attack a PPO, SAC or TQC agent",
           "qrdqn": f"QR-DQN: {_DISCRETE}", "dqn": f"DQN: {_DISCRETE}",
           "maskableppo": f"MaskablePPO: {_DISCRETE}", "ppo_mask": f"MaskablePPO: {_DISCRETE}"}


def canonical_algo(name: str, *, contrib: bool = False) -> str:
    key = str(name).lower()
    key = ALIASES.get(key, key)
    if key in _ALGOS or (contrib and key in CONTRIB_ALGOS):
        return key
    if contrib and key.replace("-", "_") in REFUSED:
        raise UserError(f"algorithm {short(name)} cannot be attacked: {REFUSED[key.replace('-', '_')]}")
    names = [*ALGO_NAMES, *CONTRIB_NAMES] if contrib else ALGO_NAMES
    raise UserError(f"unknown algorithm {name!r}; use one of {', '.join(names)}")


def algo_class(name: str) -> type:
    key = canonical_algo(name, contrib=True)
    module, cls = _ALGOS.get(key) or CONTRIB_ALGOS[key]
    return getattr(importlib.import_module(module), cls)
