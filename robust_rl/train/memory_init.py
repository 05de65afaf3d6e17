"""A memory agent that starts as its vanilla agent: the init model widened by zero input columns.

A recipe with ``prev_action: true`` trains on concat(obs, a_exec_{t-1}) (``robust_rl.envs.prev_action``), so its
observation is ``action_dim`` wider than a vanilla agent's. ``expand_for_prev_action`` writes a copy of the
vanilla model whose every network that reads the observation (the policy and value MLPs of PPO/A2C, the actor and
the critics of SAC/TD3/DDPG, NAF's trunk) gets ``action_dim`` extra input columns, all zero, placed right after
the observation columns (a Q critic reads concat(obs, action): its action columns move right, unchanged). On the
same raw observation the widened model therefore computes exactly what the vanilla one does, whatever the
appended action. The optimizer state is widened the same way (zero moments for the new columns), so the fine-tune
continues the vanilla optimizer, as a plain ``init_from`` does.

VecNormalize statistics beside the init model (``vecnormalize.pkl``) are widened too: the original columns keep
their mean and variance exactly (the same float64 values), and each appended column gets the centre and the
squared half-width of the action box, ``mean = (low + high) / 2``, ``var = ((high - low) / 2) ** 2``, so the
appended action normalises to [-1, 1], the scale of the network's other inputs whatever the box's units (for the
[-1, 1] boxes of the shipped envs that is mean 0, var 1). An unbounded action dimension gets mean 0, var 1. The
shared sample count stays the vanilla one, so training moves the new columns' statistics as slowly as the others.
"""

from __future__ import annotations

import pickle
from pathlib import Path

import gymnasium as gym
import numpy as np

from robust_rl.errors import UserError

__all__ = ["check_init_spaces", "expand_for_prev_action", "expand_vecnormalize", "init_spaces"]


def init_spaces(path: str | Path) -> tuple[gym.spaces.Space, gym.spaces.Space]:
    """(observation_space, action_space) stored in the SB3 model ``path``."""
    from stable_baselines3.common.save_util import load_from_zip_file

    data, _params, _vars = load_from_zip_file(path, device="cpu", load_data=True)
    return data["observation_space"], data["action_space"]


def check_init_spaces(path: str | Path, obs_space, act_space, *, prev_action: bool) -> bool:
    """Whether the init model ``path`` needs widening for ``prev_action`` (True) or fits the env as it is (False).
    A one-line UserError naming both shapes and the fix for any other mismatch."""
    init_obs, init_act = init_spaces(path)
    o, a, e = tuple(init_obs.shape or ()), tuple(init_act.shape or ()), tuple(obs_space.shape or ())
    d = int(np.prod(act_space.shape)) if act_space.shape else 0
    if a != tuple(act_space.shape or ()):
        raise UserError(f"init_from {str(path)!r} acts with shape {a} but the env's actions are "
                        f"{tuple(act_space.shape)}; start from a model trained on this env")
    if o == e:
        return False
    if prev_action and len(o) == 1 and len(e) == 1 and e[0] == o[0] + d:
        return True
    seen = f"{e} (the env's observation{' plus the previous action, prev_action: true' if prev_action else ''})"
    raise UserError(f"init_from {str(path)!r} observes shape {o} but this run observes {seen}; start from a model "
                    f"trained on this env{' (with or without prev_action)' if prev_action else ''} or drop init_from")


def _widen(old, new_shape: tuple, n_obs: int, d: int):
    """``old`` (rows, c) -> (rows, c + d) with d zero columns inserted at column ``n_obs``; None if that does not
    give ``new_shape``."""
    import torch

    if old.dim() != 2 or len(new_shape) != 2 or new_shape != (old.shape[0], old.shape[1] + d) or old.shape[1] < n_obs:
        return None
    zeros = torch.zeros(old.shape[0], d, dtype=old.dtype, device=old.device)
    return torch.cat([old[:, :n_obs], zeros, old[:, n_obs:]], dim=1)


def _widen_module_state(state: dict, target: dict, n_obs: int, d: int, where: str) -> dict:
    out = {}
    for key, value in state.items():
        want = tuple(target[key].shape) if key in target else None
        if want is None or tuple(value.shape) == want:
            out[key] = value
            continue
        wide = _widen(value, want, n_obs, d)
        if wide is None:
            raise UserError(f"cannot widen {where}.{key} from {tuple(value.shape)} to {want} for prev_action: this "
                            "network reads the observation in a way zero input columns cannot extend; train the "
                            "memory agent from scratch (drop init_from)")
        out[key] = wide
    return out


def _widen_optimizer_state(state: dict, optimizer, n_obs: int, d: int, where: str) -> dict:
    """An optimizer's state dict with each per-parameter moment widened like its parameter (zero columns)."""
    import torch

    params = [p for group in optimizer.param_groups for p in group["params"]]
    slots = {}
    for idx, slot in state.get("state", {}).items():
        want = tuple(params[int(idx)].shape)
        slots[idx] = {}
        for key, value in slot.items():
            if isinstance(value, torch.Tensor) and value.dim() == len(want) and tuple(value.shape) != want:
                wide = _widen(value, want, n_obs, d)
                if wide is None:
                    raise UserError(f"cannot widen {where} state {key} from {tuple(value.shape)} to {want} for "
                                    "prev_action; train the memory agent from scratch (drop init_from)")
                value = wide
            slots[idx][key] = value
    return {**state, "state": slots}


def expand_vecnormalize(src: str | Path, dst: str | Path, obs_space: gym.spaces.Box,
                        act_space: gym.spaces.Box) -> Path:
    """Write ``src``'s VecNormalize statistics widened to ``obs_space`` (obs + action columns) to ``dst``: the
    original columns unchanged, each appended column the action box's centre and squared half-width (mean 0, var
    1 where unbounded); see the module docstring."""
    with open(src, "rb") as fh:
        vn = pickle.load(fh)
    low = np.asarray(act_space.low, np.float64).reshape(-1)
    high = np.asarray(act_space.high, np.float64).reshape(-1)
    bounded = np.isfinite(low) & np.isfinite(high)
    mid = np.where(bounded, (low + high) / 2.0, 0.0)
    var = np.where(bounded, ((high - low) / 2.0) ** 2, 1.0)
    rms = vn.obs_rms
    n = np.asarray(rms.mean).shape
    if len(n) != 1 or n[0] + low.size != obs_space.shape[0]:
        raise UserError(f"VecNormalize statistics {str(src)!r} have shape {n}, which does not widen to the run's "
                        f"observations {tuple(obs_space.shape)}; use the statistics saved with the init model")
    rms.mean = np.concatenate([np.asarray(rms.mean, np.float64), mid])
    rms.var = np.concatenate([np.asarray(rms.var, np.float64), var])
    vn.observation_space = obs_space
    vn.old_obs = np.array([])
    vn.class_attributes, vn.returns = {}, np.zeros(0)  # set again by set_venv; __getstate__ drops them
    dst = Path(dst)
    dst.parent.mkdir(parents=True, exist_ok=True)
    with open(dst, "wb") as fh:
        pickle.dump(vn, fh)
    return dst


def expand_for_prev_action(init: str | Path, obs_space: gym.spaces.Box, act_space: gym.spaces.Box,
                           out_dir: str | Path, *, algo_cls) -> Path:
    """Write ``out_dir/model.zip``: the SB3 model ``init`` (saved by ``algo_cls``) widened to observe
    ``obs_space`` = concat(its observation, previous action), acting exactly as ``init`` (zero input columns), and
    ``out_dir/vecnormalize.pkl`` when ``init`` has statistics beside it (``expand_vecnormalize``). Returns the
    model path."""
    from stable_baselines3.common.save_util import load_from_zip_file
    from stable_baselines3.common.utils import get_device
    from torch.optim import Optimizer

    init, out_dir = Path(init), Path(out_dir)
    data, params, pytorch_variables = load_from_zip_file(init, device="cpu")
    n_obs = int(data["observation_space"].shape[0])
    d = int(np.prod(act_space.shape))
    data["observation_space"] = obs_space
    data["_last_obs"] = None  # the next learn() resets the env
    data["_last_original_obs"] = None
    (data.get("policy_kwargs") or {}).pop("device", None)
    model = algo_cls(policy=data["policy_class"], env=None, device=get_device("cpu"), _init_setup_model=False)
    model.__dict__.update(data)
    model._setup_model()
    names, _ = model._get_torch_save_params()
    widened = {}
    for name in names:
        target = model
        for part in name.split("."):
            target = getattr(target, part)
        if name not in params:
            continue
        if isinstance(target, Optimizer):
            widened[name] = _widen_optimizer_state(params[name], target, n_obs, d, name)
        else:
            widened[name] = _widen_module_state(params[name], target.state_dict(), n_obs, d, name)
    model.set_parameters(widened, exact_match=True, device="cpu")
    for name, value in (pytorch_variables or {}).items():
        if value is None:
            continue
        target = model
        *head, last = name.split(".")
        for part in head:
            target = getattr(target, part)
        getattr(target, last).data = value.data
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "model.zip"
    model.save(path)
    stats = init.parent / "vecnormalize.pkl"
    if stats.is_file():
        expand_vecnormalize(stats, out_dir / "vecnormalize.pkl", obs_space, act_space)
    return path
