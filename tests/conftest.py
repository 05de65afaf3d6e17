"""Shared fixtures: tiny SB3 models (untrained, net_arch=[8]) saved once per session."""

from __future__ import annotations

import os

import pytest
import torch

torch.set_num_threads(1)
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")


def _save_tiny(algo: str, env_id: str, path, **kwargs):
    import gymnasium as gym

    from robust_rl.agents.registry import algo_class

    env = gym.make(env_id)
    cls = algo_class(algo)
    extra = {"learning_starts": 0, "buffer_size": 1000} if algo in ("sac", "td3", "ddpg", "ddqn") else {}
    pk = {"net_arch": [8]}
    if algo in ("ppo", "a2c"):
        pk = {"net_arch": {"pi": [8], "vf": [8]}, "log_std_init": -1.0}
    model = cls("MlpPolicy", env, policy_kwargs=pk, seed=0, device="cpu", **extra, **kwargs)
    model.save(path)
    env.close()
    return path


@pytest.fixture(scope="session")
def tiny_models(tmp_path_factory):
    """{(algo, env_id): path to a saved untrained model}, built lazily."""
    root = tmp_path_factory.mktemp("models")
    cache: dict = {}

    def get(algo: str, env_id: str, **kwargs):
        key = (algo, env_id, tuple(sorted(kwargs.items())))
        if key not in cache:
            name = f"{algo}-{env_id}-{len(cache)}.zip"
            cache[key] = _save_tiny(algo, env_id, root / name, **kwargs)
        return cache[key]

    return get
