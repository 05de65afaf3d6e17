"""A numpy forward pass for SB3's standard MLP actors (frozen weights, float64), checked against SB3 itself.

An attacked step runs the victim's actor on one or a few states several times (nominal action, look-ahead);
for such tiny batches torch's per-op overhead is several times the arithmetic. ``numpy_actor(policy)``
returns ``f(obs_float32 (m, n)) -> mean action (m, d)`` for an ``ActorCriticPolicy`` (PPO, A2C) with a diagonal
Gaussian action distribution, a ``FlattenExtractor`` and an ``nn.Sequential`` of ``Linear`` layers and the
activations below: ``action_net(mlp_extractor.forward_actor(flatten(obs)))`` from a float64 copy of the weights
(so it agrees with torch's float32 result to about 1e-7), or ``None`` when the policy is anything else (then the
victim uses torch). The copy is taken once: use it only for models that no longer train.

The guard: before the numpy actor is handed out, it is compared with SB3's own ``get_distribution(obs).mode()``
run on a float64 copy of the policy (``SB3_CHECK_ROWS`` seeded random observations). Both then do the same
arithmetic in float64 and differ only by the order of the matrix products' sums, far below ``SB3_CHECK_RTOL``
of the magnitudes involved; any change in how SB3 composes the actor (a new layer, another head, another
preprocessing) shows as a difference of the order of the outputs. On a mismatch ``numpy_actor`` warns and
returns None, so the victim runs SB3's torch forward instead.
"""

from __future__ import annotations

import copy
import warnings
from collections.abc import Callable

import numpy as np
import torch
import torch.nn as nn

SB3_CHECK_ROWS = 8
"""Random observations (standard normal × 3, seeded) the numpy actor is compared with SB3's forward on."""
SB3_CHECK_RTOL = 1e-8
"""Allowed difference from SB3's float64 forward, relative to 1 + the largest |Σ wᵢxᵢ| magnitude bound."""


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


def _weights(module: nn.Linear) -> tuple[np.ndarray, np.ndarray | float]:
    w = module.weight.detach().cpu().numpy().astype(np.float64).T.copy()
    b = module.bias.detach().cpu().numpy().astype(np.float64) if module.bias is not None else 0.0
    return w, b


def _linear(w, b):
    return lambda x: x @ w + b


def numpy_actor(policy, *, check: bool = True) -> Callable[[np.ndarray], np.ndarray] | None:
    """Numpy twin of ``action_net(mlp_extractor.forward_actor(flatten(obs)))`` for an SB3 ActorCriticPolicy with
    a diagonal Gaussian (see the module docstring); ``check=False`` skips the comparison with SB3 (tests)."""
    from stable_baselines3.common.distributions import DiagGaussianDistribution
    from stable_baselines3.common.torch_layers import FlattenExtractor

    extractor = getattr(policy, "pi_features_extractor", None) or getattr(policy, "features_extractor", None)
    mlp = getattr(getattr(policy, "mlp_extractor", None), "policy_net", None)
    head = getattr(policy, "action_net", None)
    if not isinstance(extractor, FlattenExtractor) or not isinstance(mlp, nn.Sequential) \
            or not isinstance(head, nn.Linear) or not isinstance(getattr(policy, "action_dist", None),
                                                                  DiagGaussianDistribution):
        return None
    steps, linears = [], []
    for module in [*mlp, head]:
        if isinstance(module, nn.Linear):
            linears.append(_weights(module))
            step = _linear(*linears[-1])
        else:
            step = _activation(module)
        if step is None:
            return None
        steps.append(step)

    def forward(obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float64).reshape(len(obs), -1)
        for step in steps:
            x = step(x)
        return x

    if check:
        problem = sb3_mismatch(policy, forward, linears)
        if problem is not None:
            warnings.warn(f"the numpy actor does not reproduce this SB3 policy's forward pass ({problem}); "
                          "the victim uses SB3's torch forward instead", RuntimeWarning, stacklevel=2)
            return None
    return forward


def sb3_forward64(policy, obs: np.ndarray) -> np.ndarray:
    """SB3's own deterministic action ``policy.get_distribution(obs).mode()`` computed in float64: on a float64
    copy of the policy, with the (float32) preprocessed observations widened exactly before the extractor."""
    optimizer = getattr(policy, "optimizer", None)  # (not copied: the twin never trains)
    twin = copy.deepcopy(policy, {id(optimizer): None} if optimizer is not None else None).double()
    extractor = getattr(twin, "pi_features_extractor", None) or twin.features_extractor
    extractor.register_forward_pre_hook(lambda _module, args: tuple(a.double() for a in args))
    with torch.no_grad():
        mode = twin.get_distribution(torch.as_tensor(obs, device=twin.device)).mode()
    return mode.cpu().numpy().reshape(len(obs), -1)


def sb3_mismatch(policy, forward, linears) -> str | None:
    """Why ``forward`` is not SB3's forward of ``policy`` (float64, on seeded random observations), or None.

    A policy whose outputs are not finite (NaN weights, or finite ones that overflow) is not compared (None):
    SB3's own forward cannot run on it (torch refuses a NaN mean), and either forward gives non-finite actions,
    which the evaluation refuses in one line (``robust_rl.attacks.base.check_actions``)."""
    if not all(np.isfinite(w).all() and np.isfinite(b).all() for w, b in linears):
        return None
    obs = (np.random.default_rng(0).standard_normal((SB3_CHECK_ROWS, *policy.observation_space.shape))
           * 3).astype(np.float32)
    got = forward(obs)
    try:
        want = sb3_forward64(policy, obs)
    except ValueError:  # torch's Normal refuses a non-finite mean: SB3 cannot act on these observations either
        if not np.isfinite(got).all():
            return None  # both forwards are non-finite: the evaluation refuses such actions in one line
        raise
    if got.shape != want.shape:
        return f"shape {got.shape} against SB3's {want.shape}"
    mag = np.abs(obs.reshape(len(obs), -1).astype(np.float64))  # a bound on |Σ wᵢxᵢ| through the layers
    for w, b in linears:
        mag = mag @ np.abs(w) + np.abs(b)
    err = float(np.max(np.abs(got - want))) if got.size else 0.0
    limit = SB3_CHECK_RTOL * (1.0 + float(np.max(mag, initial=0.0)))
    if not np.isfinite(got).all() or not err <= limit:
        return f"largest difference {err:.3g} from SB3's float64 forward, allowed {limit:.3g}"
    return None
