"""Training recipes: YAML keyed by env id with a ``default:`` fallback (rl-zoo style), plain values only.

A recipe file ``train/<algo>.yaml`` looks like::

    default:               # merged under every env entry
      policy: MlpPolicy
    LunarLanderContinuous-v3:
      n_timesteps: 1000000
      n_envs: 16
      learning_rate: 3.0e-4               # or {schedule: linear, initial: 3.0e-4}
      policy_kwargs: {net_arch: {pi: [64, 64], vf: [64, 64]}, activation_fn: tanh}

An ``adversary:`` block (and each of its ``eval_attacks``) may name a threat model, ``threat: action-l2l2-h5``
(attacks/<name>.yaml or a path): it sets ``horizon``, ``spatial``, ``temporal`` (which must then not be given
too) and, for random/MAS, the per-step budget rule of the threat (b = B / H^(1/p_t), or B/H); ``budget``
stays the window budget B.

Keys that are not the runner's own (below) must be keyword arguments of the algorithm's constructor;
anything else is an error naming the key. Nothing is ``eval``-ed: activation functions are names from a
fixed table, schedules are small mappings.
"""

from __future__ import annotations

import copy
import inspect
from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml

#: Keys the runner consumes itself (everything else goes to the algorithm constructor).
RUNNER_KEYS = {
    "algo": "algorithm name (ppo, a2c, sac, td3, ddpg, ddqn/naf); defaults to the recipe file's name",
    "n_timesteps": "total environment steps",
    "n_envs": "parallel training environments",
    "normalize": "VecNormalize: true/false or {norm_obs: bool, norm_reward: bool, clip_obs: float, gamma: float}",
    "eval_freq": "evaluate every this many total steps (default 25000)",
    "eval_episodes": "episodes per evaluation (default 5)",
    "checkpoint_freq": "checkpoint every this many total steps (default 50000)",
    "env_kwargs": "keyword arguments for gymnasium.make",
    "vec_env": "dummy or subproc",
    "adversary": "in-loop adversary (see robust_rl.train.adversarial)",
    "max_cpu_s": "stop training after this many CPU seconds of the training process (--cpu-budget)",
    "init_from": "start from this model (path or zoo:NAME): fine-tuning, e.g. hardening a vanilla agent",
    "prev_action": "append the last executed action to the observation (memory; robust_rl.envs.prev_action)",
}

ACTIVATIONS = {"relu": "ReLU", "tanh": "Tanh", "elu": "ELU", "leaky_relu": "LeakyReLU", "gelu": "GELU",
               "silu": "SiLU"}


class RecipeError(ValueError):
    """A recipe file or entry is malformed; the message names the key and the fix."""


def load_recipe_file(path: str | Path) -> dict[str, Any]:
    """A recipe file's mapping: a path, a shipped recipe's name (``ppo``) or ``train/<file>`` from anywhere."""
    from robust_rl.specs import find_spec, shipped_names

    given, path = str(path), find_spec("train", path)
    if not path.is_file():
        raise RecipeError(f"recipe file {given!r} does not exist; give a path or one of the shipped recipes: "
                          f"{', '.join(shipped_names('train'))} (train/<name>.yaml)")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise RecipeError(f"recipe file {str(path)!r} is not valid YAML: {exc}".splitlines()[0]) from None
    if not isinstance(data, dict):
        raise RecipeError(f"recipe file {str(path)!r} must be a mapping of env id -> hyperparameters")
    return data


def resolve_recipe(path: str | Path, env_id: str, *, adversary: dict[str, Any] | None = None) -> dict[str, Any]:
    """The hyperparameters for ``env_id``: the ``default:`` entry updated by the env's own entry.

    ``adversary`` (the CLI's ``--adversary/--adv-*/--threat``) updates the recipe's ``adversary:`` block
    *before* its ``threat:`` is expanded, so a threat model (the recipe's or the override's) sets the horizon,
    the norms and the per-step rule of the attack actually trained against."""
    data = load_recipe_file(path)
    entry = data.get(env_id)
    if entry is None and "default" not in data:
        known = ", ".join(k for k in data if k != "default")
        raise RecipeError(f"recipe {str(path)!r} has no entry for {env_id!r} and no 'default:'; known: {known}")
    merged: dict[str, Any] = copy.deepcopy(data.get("default") or {})
    for key, value in (entry or {}).items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = {**merged[key], **value}
        else:
            merged[key] = value
    merged.setdefault("algo", Path(path).stem)
    if adversary:
        block = dict(merged.get("adversary") or {})
        if "threat" in adversary:  # the override's threat replaces what the recipe's block fixed by hand
            for key in ("horizon", "spatial", "temporal", "per_step_from_window"):
                block.pop(key, None)
        merged["adversary"] = {**block, **adversary}
    if isinstance(merged.get("adversary"), dict):
        merged["adversary"] = expand_threat(merged["adversary"], "adversary")
    return merged


def expand_threat(block: dict[str, Any], where: str = "adversary") -> dict[str, Any]:
    """An adversary block with ``threat:`` replaced by the threat model's horizon and norms (see the doc)."""
    out = dict(block)
    if isinstance(out.get("eval_attacks"), list):
        out["eval_attacks"] = [expand_threat(a, f"{where}.eval_attacks[{i}]") if isinstance(a, dict) else a
                               for i, a in enumerate(out["eval_attacks"])]
    if out.get("threat") is None:
        out.pop("threat", None)
        return out
    from robust_rl.attacks.threat import load_threat

    name = out.pop("threat")
    clash = sorted(k for k in ("horizon", "spatial", "temporal", "per_step_from_window") if k in out)
    if clash:
        raise RecipeError(f"{where}: keys {clash} are set by 'threat: {name}'; remove them")
    try:
        threat = load_threat(str(name))
    except (ValueError, FileNotFoundError) as exc:
        raise RecipeError(f"{where}.threat: {str(exc).splitlines()[0]}") from None
    if threat.relative:
        raise RecipeError(f"{where}.threat: {name} has relative budgets; adversary blocks take absolute ones")
    out.update(horizon=threat.horizon, spatial=threat.spatial, temporal=threat.temporal)
    attack = str(out.get("attack", "las")).lower()
    if attack in ("random", "mas") and "budget" in out:  # the per-step cap of the threat's rule
        out.update(budget=threat.step_cap(float(out["budget"])), per_step_from_window=False)
    return out


def schedule(value: Any, key: str) -> float | Callable[[float], float]:
    """A constant, or ``{schedule: linear, initial: x[, final: y]}`` as an SB3 progress schedule."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    if isinstance(value, dict) and value.get("schedule") == "linear" and "initial" in value:
        initial, final = float(value["initial"]), float(value.get("final", 0.0))
        return LinearSchedule(initial, final)
    raise RecipeError(f"{key}: expected a number or {{schedule: linear, initial: x}}, got {value!r}")


class LinearSchedule:
    """SB3 schedule: ``progress_remaining`` goes 1 -> 0; the value goes initial -> final. Picklable."""

    def __init__(self, initial: float, final: float = 0.0):
        self.initial, self.final = initial, final

    def __call__(self, progress_remaining: float) -> float:
        return self.final + progress_remaining * (self.initial - self.final)

    def __repr__(self) -> str:
        return f"LinearSchedule({self.initial}, {self.final})"


def policy_kwargs(raw: dict[str, Any] | None) -> dict[str, Any]:
    import torch.nn as nn

    out = dict(raw or {})
    act = out.get("activation_fn")
    if act is not None:
        if act not in ACTIVATIONS:
            raise RecipeError(f"policy_kwargs.activation_fn: unknown {act!r}; use one of {sorted(ACTIVATIONS)}")
        out["activation_fn"] = getattr(nn, ACTIVATIONS[act])
    return out


def split_recipe(recipe: dict[str, Any], algo_cls: type) -> tuple[dict[str, Any], dict[str, Any]]:
    """Split a resolved recipe into (runner options, algorithm kwargs), validating every key."""
    allowed = set(inspect.signature(algo_cls.__init__).parameters) - {"self", "env", "policy_kwargs"}
    runner, algo_kwargs = {}, {}
    for key, value in recipe.items():
        if key in RUNNER_KEYS:
            runner[key] = value
        elif key == "policy_kwargs":
            algo_kwargs[key] = policy_kwargs(value)
        elif key in allowed:
            if key in ("learning_rate", "clip_range", "clip_range_vf") and value is not None:
                value = schedule(value, key)
            algo_kwargs[key] = value
        else:
            raise RecipeError(
                f"recipe key {key!r} is neither a runner option ({', '.join(sorted(RUNNER_KEYS))}) "
                f"nor an argument of {algo_cls.__name__}; remove or rename it"
            )
    return runner, algo_kwargs
