"""What the planning attack adds to a candidate's rollout at its end: no value, a fitted value, the critic, or a tail.

A rollout still running after its s steps from episode step t is scored J = Σ_{k<s} γ^k r_{t+k} + γ^s V(s_end, t + s).
V comes from ``value``: None (no bootstrap, γ = 1 or ``gamma``); a callable ``V(obs, episode_steps)`` in env reward
units, such as ``robust_rl.eval.value_fit.fit_value``'s (γ = its ``gamma``); or ``"critic"``, the victim's own critic
for trusted agents only — the PPO value net in env reward units (VecNormalize's reward scale undone, observations
normalised as the victim does) or NAF's V(s) / reward_scale, γ = the victim's discount (1 without a critic). A critic
reads what the agent says about itself (its γ, value weights, reward scales), not only what it does. ``tail_value``
(with ``tail_policy="universal"``) replaces V: the universal pattern's return-to-go by episode step, undiscounted.
"""

from __future__ import annotations

import pickle
from collections.abc import Callable

import numpy as np
import torch

from robust_rl.errors import UserError


def _critic(victim, value_scale, gamma):
    """(V(obs) -> env reward units, γ) for a victim with a critic, else (None, 1.0)."""
    policy = getattr(victim, "policy", None)
    model = getattr(victim, "model", None)
    g = float(getattr(model, "gamma", 0.99)) if gamma is None else float(gamma)
    if policy is not None and hasattr(policy, "naf_terms"):
        scale = 1.0 / float(getattr(model, "reward_scale", 1.0)) if value_scale is None else float(value_scale)

        def v_naf(obs):
            with torch.no_grad():
                value = policy.naf_terms(victim.obs_tensor(obs))[0]
            return value.to(torch.float64).reshape(-1).numpy() * scale

        return v_naf, g
    if policy is not None and hasattr(policy, "predict_values"):
        scale = _reward_scale(victim) if value_scale is None else float(value_scale)

        def v_ppo(obs):
            with torch.no_grad():
                value = policy.predict_values(victim.obs_tensor(obs))
            return value.to(torch.float64).reshape(-1).numpy() * scale

        return v_ppo, g
    return None, 1.0


def _reward_scale(victim) -> float:
    """VecNormalize's return std, by which PPO's value net was trained on scaled rewards (1 if not)."""
    scale = getattr(victim, "reward_scale", None)
    if scale is not None:
        return float(scale)
    path = getattr(victim, "vecnormalize_path", None)
    if not path:
        return 1.0
    with open(path, "rb") as fh:
        vn = pickle.load(fh)  # the same statistics file the victim's loader already read
    if not getattr(vn, "norm_reward", False):
        return 1.0
    return float(np.sqrt(vn.ret_rms.var + vn.epsilon))


def check_value(value):
    """``value`` as given when it is None, ``"critic"`` or a callable; otherwise a one-line ``UserError``."""
    if value is not None and value != "critic" and not callable(value):
        raise UserError(f"value must be None (no bootstrap), 'critic' (the victim's own critic: trusted agents "
                         f"only) or a callable V(obs, episode_steps) such as fit_value's, got {value!r}")
    return value


def bootstrap_value(victim, *, bootstrap: bool, value, tail_value, value_scale: float | None,
                    gamma: float | None) -> tuple[Callable | None, float]:
    """(V(obs, episode_steps) in env reward units or None, γ of the rollouts) — see the module doc."""
    if not bootstrap or tail_value is not None:
        return None, 1.0
    if value is None:
        return None, 1.0 if gamma is None else gamma
    if value == "critic":  # the victim's own critic: it reads what the agent says about itself
        fn, g = _critic(victim, value_scale, gamma)
        if fn is None:
            return None, 1.0
        return (lambda obs, _steps: fn(obs)), g
    g = gamma if gamma is not None else float(getattr(value, "gamma", 1.0))
    return value, g


def add_terminal_value(J: np.ndarray, out, t_start: np.ndarray, *, value, gamma: float,
                       tail_value: np.ndarray | None) -> None:
    """Add, in place, the value at the end of each rollout still alive to its return J (m, C).

    ``out``: the rollouts (``robust_rl.envs.rollout.closed_loop``'s result: steps, alive, final_obs, each (m, C));
    ``t_start`` (m,): the rows' episode steps at the rollouts' start."""
    if not out.alive.any() or (tail_value is None and value is None):
        return
    live = out.alive
    t_end = np.repeat(t_start, J.shape[1]).reshape(J.shape) + out.steps  # episode step
    if tail_value is not None:
        V = tail_value
        J[live] += np.where(t_end[live] < V.shape[0], V[np.minimum(t_end[live], V.shape[0] - 1)], 0.0)
    else:
        J[live] += gamma ** out.steps[live] * value(out.final_obs[live], t_end[live])


def value_config(value):
    """How ``value`` is recorded in an attack's config: None, ``"critic"``, or the callable's own config."""
    if value is None or isinstance(value, str):
        return value
    config = getattr(value, "config", None)
    return config() if callable(config) else type(value).__name__


def tail_value_array(value) -> np.ndarray | None:
    """``tail_value`` as a finite 1-D float64 array (return-to-go by episode step), or None."""
    if value is None:
        return None
    v = np.asarray(value, dtype=np.float64)
    if v.ndim != 1 or v.size < 1 or not np.isfinite(v).all():
        raise UserError(f"tail_value must be a finite 1-D array (return-to-go by episode step), got shape "
                         f"{v.shape}; build it with universal.universal_tail_value(reward_traces)")
    return v
