"""A numpy forward pass for SB3's standard MLP actors (frozen weights, float64).

An attacked step runs the victim's actor on one or a few states several times (nominal action, look-ahead);
for such tiny batches torch's per-op overhead is several times the arithmetic. ``numpy_actor(policy)``
returns ``f(obs_float32 (m, n)) -> mean action (m, d)`` computing exactly the same function from a copy of
the weights (float64, so it agrees with torch's float32 result to ~1e-7), or ``None`` when the policy is not a
plain MLP (then the victim uses torch). The copy is taken once: use it only for models that no longer train.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch.nn as nn


def _activation(module: nn.Module) -> Callable[[np.ndarray], np.ndarray] | None:
    if isinstance(module, nn.Tanh):
        return np.tanh
    if isinstance(module, nn.ReLU):
        return lambda x: np.maximum(x, 0.0)
    if isinstance(module, nn.LeakyReLU):
        slope = float(module.negative_slope)
        return lambda x: np.where(x >= 0, x, slope * x)
    if isinstance(module, nn.ELU):
        alpha = float(module.alpha)
        return lambda x: np.where(x > 0, x, alpha * np.expm1(np.minimum(x, 0.0)))
    if isinstance(module, nn.SiLU):
        return lambda x: x / (1.0 + np.exp(-x))
    if isinstance(module, nn.Identity):
        return lambda x: x
    return None


def _linear(module: nn.Linear):
    w = module.weight.detach().cpu().numpy().astype(np.float64).T.copy()
    b = module.bias.detach().cpu().numpy().astype(np.float64) if module.bias is not None else 0.0
    return lambda x: x @ w + b


def numpy_actor(policy) -> Callable[[np.ndarray], np.ndarray] | None:
    """Numpy twin of ``action_net(mlp_extractor.forward_actor(flatten(obs)))`` for an SB3 ActorCriticPolicy."""
    from stable_baselines3.common.torch_layers import FlattenExtractor

    extractor = getattr(policy, "pi_features_extractor", None) or getattr(policy, "features_extractor", None)
    mlp = getattr(getattr(policy, "mlp_extractor", None), "policy_net", None)
    head = getattr(policy, "action_net", None)
    if not isinstance(extractor, FlattenExtractor) or not isinstance(mlp, nn.Sequential) \
            or not isinstance(head, nn.Linear):
        return None
    steps = []
    for module in mlp:
        step = _linear(module) if isinstance(module, nn.Linear) else _activation(module)
        if step is None:
            return None
        steps.append(step)
    steps.append(_linear(head))

    def forward(obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float64).reshape(len(obs), -1)
        for step in steps:
            x = step(x)
        return x

    return forward
