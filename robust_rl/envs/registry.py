"""Which env ids exist and which simulator family (snapshot method) each belongs to."""

from __future__ import annotations

import difflib

PAPER_ENVS = (
    "LunarLanderContinuous-v3",
    "BipedalWalker-v3",
    "Hopper-v5",
    "HalfCheetah-v5",
    "Walker2d-v5",
)


def check_env_id(env_id: str) -> str:
    """Return ``env_id`` if gymnasium knows it, else raise ValueError naming close matches."""
    import gymnasium as gym

    if not isinstance(env_id, str) or env_id not in gym.registry:
        known = list(gym.registry)
        close = difflib.get_close_matches(str(env_id), known, n=3, cutoff=0.5)
        hint = f"did you mean {', '.join(close)}?" if close else f"paper envs: {', '.join(PAPER_ENVS)}"
        raise ValueError(f"unknown env id {env_id!r}; {hint}")
    return env_id


def env_family(env_id: str) -> str:
    """'mujoco' (in-process physics state), or 'forked' (exact copy by forking an env server)."""
    import gymnasium as gym

    spec = gym.spec(check_env_id(env_id))
    entry = spec.entry_point if isinstance(spec.entry_point, str) else ""
    if entry.startswith("gymnasium.envs.mujoco"):
        return "mujoco"
    return "forked"
