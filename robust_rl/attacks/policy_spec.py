"""``policy_spec(victim)``: a picklable, torch-free description of a victim's deterministic policy.

Env servers run virtual rollouts inside themselves (``robust_rl.envs._numpy_loop.policy_forward``) so that one
request serves a whole look-ahead; they need the victim's action function without torch. The spec is the
same computation as the victim's numpy fast path (``agents/fast_mlp.py``): VecNormalize observation
statistics, the float64 copy of an SB3 MLP actor (``x @ W + b`` and the activation), and the conversion to
env units (the squashed box or a clip). ``None`` when the victim is not such a policy (NAF, SAC/TD3 actors,
non-MLP extractors): callers then step virtual copies through the main process.
"""

from __future__ import annotations

import numpy as np

_ACTIVATIONS = {"Tanh": "tanh", "ReLU": "relu", "Identity": "identity", "SiLU": "silu"}


def _layer(module):
    import torch.nn as nn

    if isinstance(module, nn.Linear):
        w = module.weight.detach().cpu().numpy().astype(np.float64).T.copy()
        b = module.bias.detach().cpu().numpy().astype(np.float64) if module.bias is not None else 0.0
        return ("linear", w, b)
    if isinstance(module, nn.LeakyReLU):
        return ("leaky_relu", float(module.negative_slope))
    if isinstance(module, nn.ELU):
        return ("elu", float(module.alpha))
    kind = _ACTIVATIONS.get(type(module).__name__)
    return None if kind is None else (kind,)


def policy_spec(victim, deterministic: bool = True) -> dict | None:
    """The spec of ``victim``'s deterministic action (raw observations -> env units), or None."""
    if not deterministic or getattr(victim, "_fast", None) is None:
        return None  # only Gaussian MLP policies with the numpy twin: their deterministic action is the mean
    policy = victim.policy
    mlp = getattr(getattr(policy, "mlp_extractor", None), "policy_net", None)
    head = getattr(policy, "action_net", None)
    if mlp is None or head is None:
        return None
    layers = [_layer(m) for m in mlp] + [_layer(head)]
    if any(layer is None for layer in layers):
        return None
    norm = victim.normalizer
    return {"layers": layers,
            "normalizer": None if norm is None else (norm.mean, norm.std, norm.clip_obs),
            "squash": bool(policy.squash_output),
            "low": victim.low.numpy().astype(np.float64), "high": victim.high.numpy().astype(np.float64)}
