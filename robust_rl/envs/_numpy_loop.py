"""The victim's numpy policy and one closed-loop rollout with it: what an env server runs in its forked copies.

Torch-free (numpy only, imported on first use): env servers hold Box2D simulators in small processes that
never load torch.
"""

from __future__ import annotations

__all__ = ["closed_loop_rollout", "policy_forward"]


def policy_forward(spec: dict, obs):
    """The victim's deterministic action for a batch of raw observations, from a numpy spec (torch-free twin
    of ``robust_rl.agents.fast_mlp`` + the victim's observation normalisation and action units; built by
    ``robust_rl.attacks.policy_spec``). Same arithmetic, so the same actions bit for bit on the same batch."""
    import numpy as np

    x = np.asarray(obs)
    norm = spec.get("normalizer")
    if norm is not None:
        mean, std, clip = norm
        x = np.clip((x - mean) / std, -clip, clip).astype(np.float32)
    x = np.asarray(x, dtype=np.float32).astype(np.float64).reshape(len(x), -1)
    for layer in spec["layers"]:
        kind = layer[0]
        if kind == "linear":
            x = x @ layer[1] + layer[2]
        elif kind == "tanh":
            x = np.tanh(x)
        elif kind == "relu":
            x = np.maximum(x, 0.0)
        elif kind == "leaky_relu":
            x = np.where(x >= 0, x, layer[1] * x)
        elif kind == "elu":
            x = np.where(x > 0, x, layer[1] * np.expm1(np.minimum(x, 0.0)))
        elif kind == "silu":
            x = x / (1.0 + np.exp(-x))
        elif kind != "identity":
            raise ValueError(f"unknown layer {kind!r} in policy spec")
    low, high = spec["low"], spec["high"]
    x = x.reshape((-1, *low.shape)).astype(np.float64)
    if spec["squash"]:
        return low + 0.5 * (x + 1.0) * (high - low)
    return np.clip(x, low, high)


def closed_loop_rollout(env, obs, spec, deltas, gamma, record, cast):
    """One closed-loop rollout of ``env`` from ``obs`` (the victim's nominal action plus each δ of ``deltas``,
    clipped): (discounted return, alive, last obs, steps, states, nominal actions). Steps ``env`` itself: call
    it in a forked copy."""
    import numpy as np

    space = env.action_space
    ret, discount, alive, steps = 0.0, 1.0, True, 0
    states, actions = [], []
    for delta in deltas:
        nominal = policy_forward(spec, np.asarray(obs)[None])[0]
        action = np.clip(nominal + delta, space.low, space.high)
        if cast:  # as evaluate() sends actions to the real env; LAS's look-ahead steps float64 ones
            action = action.astype(space.dtype)
        obs, reward, terminated, truncated, _info = env.step(action)
        ret += discount * float(reward)
        discount *= gamma
        steps += 1
        if record:
            states.append(obs)
            actions.append(nominal)
        if terminated or truncated:
            alive = not terminated and not truncated
            break
    return ret, alive, obs, steps, states, actions
