"""Which env ids exist and which simulator family (snapshot method) each belongs to."""

from __future__ import annotations

import difflib

from robust_rl.errors import UserError

PAPER_ENVS = (
    "LunarLanderContinuous-v3",
    "BipedalWalker-v3",
    "Hopper-v5",
    "HalfCheetah-v5",
    "Walker2d-v5",
)


#: Modules imported so far by ``import_gym_packages`` (in this process; env servers import them too).
GYM_PACKAGES: list[str] = []


def import_gym_packages(names) -> list[str]:
    """Import each module of ``names`` (``--gym-packages``) so that the envs it registers exist, here and in the
    env servers (``robust_rl.envs.remote`` imports ``GYM_PACKAGES`` in its zygote before making an env).
    One-line UserError naming a module that cannot be imported."""
    import importlib

    from robust_rl.errors import UserError, short

    for name in names or ():
        if not isinstance(name, str) or not all(part.isidentifier() for part in name.split(".")):
            raise UserError(f"--gym-packages: {short(name)} is not a module name; give importable names, e.g. "
                            "--gym-packages my_envs")
        try:
            importlib.import_module(name)
        except Exception as exc:  # ImportError, or the package's own error while registering
            why = str(exc).strip().splitlines()[0][:160] if str(exc).strip() else ""
            raise UserError(f"--gym-packages: cannot import {short(name)} ({type(exc).__name__}"
                            f"{': ' + why if why else ''}); pip install it or fix the name") from None
        if name not in GYM_PACKAGES:
            GYM_PACKAGES.append(name)
    return list(GYM_PACKAGES)


def check_env_id(env_id: str) -> str:
    """Return ``env_id`` if gymnasium knows it, else raise ValueError naming close matches."""
    import gymnasium as gym

    if not isinstance(env_id, str) or env_id not in gym.registry:
        known = list(gym.registry)
        close = difflib.get_close_matches(str(env_id), known, n=3, cutoff=0.5)
        hint = f"did you mean {', '.join(close)}?" if close else f"paper envs: {', '.join(PAPER_ENVS)}"
        raise UserError(f"unknown env id {env_id!r}; {hint}")
    return env_id


def env_family(env_id: str) -> str:
    """'mujoco' (in-process physics state), or 'forked' (exact copy by forking an env server)."""
    import gymnasium as gym

    spec = gym.spec(check_env_id(env_id))
    entry = spec.entry_point if isinstance(spec.entry_point, str) else ""
    if entry.startswith("gymnasium.envs.mujoco"):
        return "mujoco"
    return "forked"
