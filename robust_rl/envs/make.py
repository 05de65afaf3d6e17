"""``make_env``: a gymnasium env with exact snapshots, chosen per simulator family."""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from robust_rl.envs.registry import check_env_id, env_family
from robust_rl.errors import UserError

SNAPSHOT_METHODS = ("auto", "mujoco", "hybrid", "fork", "replay")


# Box2D envs that keep their b2World across resets (bodies are destroyed and recreated in the same world):
# the world's internal history changes later contacts, so reset + replay does not reproduce a state bit for
# bit (measured: BipedalWalker diverges within 40 steps). LunarLander builds a new world at every reset.
_REPLAY_UNSAFE = ("gymnasium.envs.box2d.bipedal_walker", "gymnasium.envs.box2d.car_racing")


def _entry(env_id: str) -> str:
    import gymnasium as gym

    entry = gym.spec(env_id).entry_point
    return entry if isinstance(entry, str) else ""


def _replay_is_exact(env_id: str) -> bool:
    return not _entry(env_id).startswith(_REPLAY_UNSAFE)


def _make_mujoco(env_id: str, kwargs: dict) -> gym.Env:
    try:
        return gym.make(env_id, **kwargs)
    except ImportError as err:  # e.g. Pusher-v4, which gymnasium builds only with mujoco<3
        name, _, _ = env_id.rpartition("-v")
        newer = sorted((k for k in gym.registry if k.rpartition("-v")[0] == name and k != env_id),
                       key=lambda k: int(k.rpartition("-v")[2]) if k.rpartition("-v")[2].isdigit() else -1)
        hint = f"use {newer[-1]!r}" if newer else "install the simulator version it needs"
        reason = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise UserError(f"{env_id!r} cannot be built with this MuJoCo ({reason}); {hint}") from None


def make_env(env_id: str, seed: int | None = None, *, snapshot: str = "auto", **kwargs: Any) -> gym.Env:
    """Create ``env_id`` so that ``capture``/``restore``/``fork`` are exact.

    snapshot: ``"auto"`` (MuJoCo: in-process physics state, O(1); LunarLander: ``"hybrid"``; anything else,
    BipedalWalker included: ``"fork"``),
    ``"fork"`` (the env runs in a forkable torch-free server process, O(1) per snapshot but a few IPC round
    trips), ``"replay"`` (in-process, reset + replay of the episode's actions, O(t) per restore),
    ``"hybrid"`` (replay while the episode is shorter than ``HYBRID_SWITCH_AT`` steps, forks after; for
    deterministic simulators whose reset rebuilds all state; BipedalWalker and CarRacing raise), or ``"mujoco"``.
    seed: if given, the env is reset once with it (and its action space seeded), gymnasium's convention
    for seeding a fresh env. Extra keyword arguments go to ``gymnasium.make``.
    """
    check_env_id(env_id)
    if snapshot not in SNAPSHOT_METHODS:
        raise UserError(f"unknown snapshot method {snapshot!r}; use one of {', '.join(SNAPSHOT_METHODS)}")
    family = env_family(env_id)
    method = snapshot
    if snapshot == "auto":
        hybrid = _entry(env_id).startswith("gymnasium.envs.box2d") and _replay_is_exact(env_id)
        method = "mujoco" if family == "mujoco" else ("hybrid" if hybrid else "fork")
    if method in ("replay", "hybrid") and not _replay_is_exact(env_id):
        raise UserError(f"replay snapshots are not exact for {env_id!r} (its Box2D world persists across resets, "
                         f"so a replayed state drifts); use snapshot='fork' (or 'auto')")
    if method == "mujoco":
        if family != "mujoco":
            raise UserError(f"{env_id!r} is not a MuJoCo env; use snapshot='hybrid', 'fork' or 'replay'")
        from robust_rl.envs.mujoco_state import MujocoExactEnv

        env = MujocoExactEnv(_make_mujoco(env_id, kwargs), env_id, kwargs)
    elif method == "hybrid":
        from robust_rl.envs.hybrid import HybridExactEnv

        env = HybridExactEnv(env_id, kwargs)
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
