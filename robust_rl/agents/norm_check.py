"""Does an SB3 model look trained on VecNormalize'd observations? The check behind the loud warning when a zip
is evaluated without statistics (``load_agent`` sets ``victim.stats_warning``; the CLI prints it).

Two signals, the first that can answer wins:

1. **SB3's saved training state** (exact where it answers). ``learn()`` sets ``_last_original_obs`` at its start
   only under VecNormalize (``BaseAlgorithm._setup_learn``); on-policy algorithms (PPO, A2C, TRPO) never touch it
   again, and ``model.save`` keeps it. So for them: stored -> normalised; absent while ``_last_obs`` is stored ->
   raw. Off-policy algorithms (SAC, TD3, DDPG, TQC, CrossQ, NAF) overwrite it on every step with or without
   VecNormalize (the previous raw observation), so there it cannot tell.
2. **The first layer's pre-activations** (for the rest): the rms of ``W x + b`` over raw observations (8 resets,
   up to 50 random-action steps each) divided by its rms over standard-normal inputs (what normalised
   observations look like). Above ``RATIO_THRESHOLD``: looks normalised.

Measured on the 15 zoo agents (``benchmarks/obs_norm_signal.py``, ``benchmarks/results/obs_norm_signal.json``):
signal 1 answers for the 11 PPO agents, all rightly, and cannot tell for the 4 NAF ones; signal 2 separates all
15, raw-trained agents at most 0.41, normalised ones at least 0.61 (x1.51), the threshold 0.51 x1.25 above the
one and x1.21 below the other. Signal 2 is the weaker: it was measured on five envs, with normalised agents of
one family (PPO), and no raw-trained MuJoCo agent; its message says what it measured.
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: Signal 2's threshold: about the geometric middle of the zoo's raw maximum (0.407) and normalised minimum (0.615).
RATIO_THRESHOLD = 0.51
RESETS, STEPS = 8, 50

__all__ = ["RATIO_THRESHOLD", "NormalisationWarning", "first_layer", "normalisation_evidence", "preactivation_ratio",
           "raw_observations", "training_state_says"]


class NormalisationWarning(UserWarning):
    """A model that looks trained on normalised observations is loaded without statistics."""


def training_state_says(model) -> bool | None:
    """Signal 1: True (trained on normalised observations), False (on raw ones), None (cannot tell: no training
    state saved, or an off-policy model whose state reads the same either way)."""
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

    last = getattr(model, "_last_obs", None)
    orig = getattr(model, "_last_original_obs", None)
    if orig is None:  # learn() sets it at the start under VecNormalize, for every algorithm
        return None if last is None else False
    if isinstance(model, OffPolicyAlgorithm):  # set on every step, with or without VecNormalize
        return None
    return True


def first_layer(policy, obs_dim: int) -> tuple[np.ndarray, np.ndarray] | None:
    """(W, b) of the policy's first linear layer on the flattened observation (the actor's, in module order)."""
    import torch

    for module in policy.modules():
        if isinstance(module, torch.nn.Linear) and module.in_features == obs_dim:
            bias = module.bias if module.bias is not None else torch.zeros(module.out_features)
            return module.weight.detach().double().cpu().numpy(), bias.detach().double().cpu().numpy()
    return None


def raw_observations(env_id: str, env_kwargs: dict | None = None, *, resets: int = RESETS, steps: int = STEPS,
                     seed: int = 1000) -> np.ndarray:
    """Raw observations of ``env_id``: ``resets`` resets, each followed by up to ``steps`` uniform random actions."""
    import gymnasium as gym

    out = []
    for k in range(resets):
        env = gym.make(env_id, **(env_kwargs or {}))
        try:
            obs, _ = env.reset(seed=seed + k)
            env.action_space.seed(seed + k)
            out.append(np.asarray(obs, dtype=np.float64).ravel())
            for _ in range(steps):
                obs, _r, terminated, truncated, _info = env.step(env.action_space.sample())
                out.append(np.asarray(obs, dtype=np.float64).ravel())
                if terminated or truncated:
                    break
        finally:
            env.close()
    return np.stack(out)


def preactivation_ratio(policy, raw: np.ndarray, *, samples: int = 2000) -> float | None:
    """Signal 2: rms(W x + b) over the raw observations ``raw`` (n, d) / rms(W u + b) over u ~ N(0, I)."""
    layer = first_layer(policy, raw.shape[1])
    if layer is None:
        return None
    W, b = layer
    unit = np.random.default_rng(0).normal(size=(samples, raw.shape[1]))
    rms_raw = float(np.sqrt(np.mean((raw @ W.T + b) ** 2)))
    rms_unit = float(np.sqrt(np.mean((unit @ W.T + b) ** 2)))
    return rms_raw / rms_unit if rms_unit > 0 and np.isfinite(rms_raw) else None


def normalisation_evidence(model, env_id: str | None, env_kwargs: dict | None = None) -> dict[str, Any]:
    """``{"normalised": True | False | None, "signal": "training state" | "first layer" | None, "ratio": float?}``
    for ``model`` (an SB3 algorithm). The first-layer fallback needs ``env_id``, a flat Box observation space
    and a trained model (``num_timesteps > 0``); otherwise the answer is None (cannot tell)."""
    said = training_state_says(model)
    if said is not None:
        return {"normalised": said, "signal": "training state"}
    import gymnasium as gym

    space = getattr(model, "observation_space", None)
    if env_id is None or not isinstance(space, gym.spaces.Box) or not getattr(model, "num_timesteps", 0):
        return {"normalised": None, "signal": None}
    try:
        raw = raw_observations(env_id, env_kwargs)
    except Exception:  # the env is checked (one line) where the evaluation makes it; here we just cannot tell
        return {"normalised": None, "signal": None}
    ratio = preactivation_ratio(model.policy, raw) if raw.shape[1] == int(np.prod(space.shape)) else None
    if ratio is None:
        return {"normalised": None, "signal": None}
    return {"normalised": ratio > RATIO_THRESHOLD, "signal": "first layer", "ratio": ratio}
