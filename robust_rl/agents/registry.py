"""Algorithm names -> SB3 classes. ``ddqn`` (alias ``naf``) is robust_rl's NAF double-Q learner."""

from __future__ import annotations

import importlib

_ALGOS = {
    "ppo": ("stable_baselines3", "PPO"),
    "a2c": ("stable_baselines3", "A2C"),
    "sac": ("stable_baselines3", "SAC"),
    "td3": ("stable_baselines3", "TD3"),
    "ddpg": ("stable_baselines3", "DDPG"),
    "ddqn": ("robust_rl.agents.naf", "NAF"),
}
ALIASES = {"naf": "ddqn"}
ALGO_NAMES = sorted([*_ALGOS, *ALIASES])


def canonical_algo(name: str) -> str:
    key = str(name).lower()
    key = ALIASES.get(key, key)
    if key not in _ALGOS:
        raise ValueError(f"unknown algorithm {name!r}; use one of {', '.join(ALGO_NAMES)}")
    return key


def algo_class(name: str) -> type:
    module, cls = _ALGOS[canonical_algo(name)]
    return getattr(importlib.import_module(module), cls)
