"""``make_env``: a gymnasium env with exact snapshots, chosen per simulator family."""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from robust_rl.envs.registry import check_env_id, env_family

SNAPSHOT_METHODS = ("auto", "mujoco", "fork", "replay")


def make_env(env_id: str, seed: int | None = None, *, snapshot: str = "auto", **kwargs: Any) -> gym.Env:
    """Create ``env_id`` so that ``capture``/``restore``/``fork`` are exact.

    snapshot: ``"auto"`` (MuJoCo: in-process physics state, O(1); everything else, Box2D included: the env
    runs in a forkable torch-free server process, O(1) per snapshot), ``"fork"``, ``"replay"`` (in-process,
    reset + replay of the episode's actions, O(t) per restore), or ``"mujoco"``.
    seed: if given, the env is reset once with it (and its action space seeded), gymnasium's convention
    for seeding a fresh env. Extra keyword arguments go to ``gymnasium.make``.
    """
    check_env_id(env_id)
    if snapshot not in SNAPSHOT_METHODS:
        raise ValueError(f"unknown snapshot method {snapshot!r}; use one of {', '.join(SNAPSHOT_METHODS)}")
    family = env_family(env_id)
    method = ("mujoco" if family == "mujoco" else "fork") if snapshot == "auto" else snapshot
    if method == "mujoco":
        if family != "mujoco":
            raise ValueError(f"{env_id!r} is not a MuJoCo env; use snapshot='fork' or 'replay'")
        from robust_rl.envs.mujoco_state import MujocoExactEnv

        env = MujocoExactEnv(gym.make(env_id, **kwargs), env_id, kwargs)
    elif method == "replay":
        from robust_rl.envs.replay import ReplayExactEnv

        env = ReplayExactEnv(gym.make(env_id, **kwargs), env_id, kwargs)
    else:
        from robust_rl.envs.remote import RemoteEnv

        env = RemoteEnv(env_id, **kwargs)
    if seed is not None:
        env.reset(seed=int(seed))
        env.action_space.seed(int(seed))
    return env
