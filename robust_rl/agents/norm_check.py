"""Does an SB3 model look trained on VecNormalize'd observations? The check behind the loud warning when a zip
is evaluated without statistics (``load_agent`` sets ``victim.stats_warning``; the CLI prints it).

Both signals read the training state ``model.save`` keeps: ``_last_obs`` (the last observation the policy was
fed: normalised under VecNormalize) and ``_last_original_obs``.

1. **On-policy (PPO, A2C, TRPO): exact.** ``learn()`` sets ``_last_original_obs`` at its start only under
   VecNormalize (``BaseAlgorithm._setup_learn``) and on-policy algorithms never touch it again. Stored ->
   normalised; absent while ``_last_obs`` is stored -> raw.
2. **Off-policy (SAC, TD3, DDPG, TQC, CrossQ, NAF): the one-step jump.** These overwrite
   ``_last_original_obs`` on every step: under VecNormalize with the raw twin of ``_last_obs``, without it with the
   observation one step *before* ``_last_obs``. So without VecNormalize the two are one env step apart, and with
   it they differ by the normalisation. The statistic is the median over dimensions of
   ``|_last_obs - _last_original_obs|`` in units of the env's typical one-step change (rms over random-action
   rollouts: 8 resets, up to 50 steps each); above ``JUMP_THRESHOLD``: normalised.

Neither signal can answer for a zip saved before ``learn()`` ran (no training state); then nothing is said beyond
the "observation statistics: none" line every evaluation prints.

Measured (``benchmarks/obs_norm_signal.py``, ``benchmarks/results/obs_norm_signal.json``): right on all 15 zoo
agents (signal 1 on the 11 PPO ones, signal 2 on the 4 NAF ones, jumps 0.01 to 0.54). On SAC models trained
briefly with and without VecNormalize on six envs (18 each way), raw jumps (and the zoo's) are at most 1.30, so
``JUMP_THRESHOLD`` = 2 sits x1.54 above them and raised no false alarm in 22 raw models; it caught 13 of the 18
normalised ones (2.5 to 163), and missed HalfCheetah's three (0.76 to 0.83), one Hopper (1.19) and one Pendulum
(1.47): no alarm there, the price of no false ones. The first layer's pre-activation scale on raw observations, also
measured there, separates the zoo (raw-trained at most 0.41, normalised at least 0.61) but is not used: untrained
networks score what the normalised agents score (Hopper about 1.2, Walker2d 4), so it measures the env's raw
observation scale, and it would raise false alarms on raw-trained off-policy MuJoCo agents, the rl-zoo's SAC and
TQC among them.
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: Signal 2: a one-step jump (median, in units of the env's typical one-step change) above this is normalisation.
JUMP_THRESHOLD = 2.0
RESETS, STEPS = 8, 50

__all__ = ["JUMP_THRESHOLD", "NormalisationWarning", "first_layer", "normalisation_evidence", "one_step_jump",
           "preactivation_ratio", "random_rollouts", "training_state_says"]


class NormalisationWarning(UserWarning):
    """A model that looks trained on normalised observations is loaded without statistics."""


def _is_off_policy(model) -> bool:
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

    return isinstance(model, OffPolicyAlgorithm)


def training_state_says(model) -> bool | None:
    """Signal 1: True (trained on normalised observations), False (on raw ones), None (cannot tell: no training
    state saved, or an off-policy model, whose ``_last_original_obs`` is stored either way)."""
    last = getattr(model, "_last_obs", None)
    orig = getattr(model, "_last_original_obs", None)
    if orig is None:  # learn() sets it at the start under VecNormalize, for every algorithm
        return None if last is None else False
    return None if _is_off_policy(model) else True


def random_rollouts(env_id: str, env_kwargs: dict | None = None, *, resets: int = RESETS, steps: int = STEPS,
                    seed: int = 1000) -> list[np.ndarray]:
    """Raw observations of ``env_id``, one (T, d) array per episode: ``resets`` resets, each followed by up to
    ``steps`` uniform random actions."""
    import gymnasium as gym

    out = []
    for k in range(resets):
        env = gym.make(env_id, **(env_kwargs or {}))
        try:
            obs, _ = env.reset(seed=seed + k)
            env.action_space.seed(seed + k)
            episode = [np.asarray(obs, dtype=np.float64).ravel()]
            for _ in range(steps):
                obs, _r, terminated, truncated, _info = env.step(env.action_space.sample())
                episode.append(np.asarray(obs, dtype=np.float64).ravel())
                if terminated or truncated:
                    break
        finally:
            env.close()
        out.append(np.stack(episode))
    return out


def one_step_jump(model, rollouts: list[np.ndarray]) -> float | None:
    """Signal 2: median over dimensions (and rows) of |_last_obs - _last_original_obs| / the rms one-step change of
    each dimension over ``rollouts``; None without both observations or when their shapes do not match."""
    last, orig = getattr(model, "_last_obs", None), getattr(model, "_last_original_obs", None)
    if last is None or orig is None or isinstance(last, dict) or isinstance(orig, dict):
        return None
    try:
        last, orig = np.asarray(last, dtype=np.float64), np.asarray(orig, dtype=np.float64)
    except (TypeError, ValueError):
        return None
    steps = [np.diff(ep, axis=0) for ep in rollouts if len(ep) > 1]
    if last.shape != orig.shape or not steps or last.size == 0:
        return None
    scale = np.sqrt(np.mean(np.square(np.concatenate(steps)), axis=0))
    d = scale.shape[0]
    if last.size % d:
        return None
    jumps = np.abs(last - orig).reshape(-1, d) / (scale + 1e-6)
    value = float(np.median(jumps))
    return value if np.isfinite(value) else None


def first_layer(policy, obs_dim: int) -> tuple[np.ndarray, np.ndarray] | None:
    """(W, b) of the policy's first linear layer on the flattened observation (the actor's, in module order)."""
    import torch

    for module in policy.modules():
        if isinstance(module, torch.nn.Linear) and module.in_features == obs_dim:
            bias = module.bias if module.bias is not None else torch.zeros(module.out_features)
            return module.weight.detach().double().cpu().numpy(), bias.detach().double().cpu().numpy()
    return None


def preactivation_ratio(policy, raw: np.ndarray, *, samples: int = 2000) -> float | None:
    """rms(W x + b) over the raw observations ``raw`` (n, d) / rms(W u + b) over u ~ N(0, I). Measured, not used
    (see the module doc: it follows the env's observation scale more than the training)."""
    layer = first_layer(policy, raw.shape[1])
    if layer is None:
        return None
    W, b = layer
    unit = np.random.default_rng(0).normal(size=(samples, raw.shape[1]))
    rms_raw = float(np.sqrt(np.mean((raw @ W.T + b) ** 2)))
    rms_unit = float(np.sqrt(np.mean((unit @ W.T + b) ** 2)))
    return rms_raw / rms_unit if rms_unit > 0 and np.isfinite(rms_raw) else None


def normalisation_evidence(model, env_id: str | None, env_kwargs: dict | None = None) -> dict[str, Any]:
    """``{"normalised": True | False | None, "signal": "training state" | "one-step jump" | None, "jump": float?}``
    for ``model`` (an SB3 algorithm). The one-step jump needs ``env_id`` (for the env's typical step); without
    it, or without a training state, the answer is None (cannot tell)."""
    said = training_state_says(model)
    if said is not None:
        return {"normalised": said, "signal": "training state"}
    if env_id is None or not _is_off_policy(model) or getattr(model, "_last_original_obs", None) is None:
        return {"normalised": None, "signal": None}
    try:
        rollouts = random_rollouts(env_id, env_kwargs)
    except Exception:  # the env is checked (one line) where the evaluation makes it; here we just cannot tell
        return {"normalised": None, "signal": None}
    jump = one_step_jump(model, rollouts)
    if jump is None:
        return {"normalised": None, "signal": None}
    return {"normalised": jump > JUMP_THRESHOLD, "signal": "one-step jump", "jump": jump}
