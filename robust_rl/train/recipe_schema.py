"""The JSON Schemas of a training recipe: the file (env id -> entry) and one resolved entry for an algorithm."""

from __future__ import annotations

from typing import Any

from robust_rl.spec_schema import COUNT, FLAG, NUMBER

__all__ = ["ACTIVATIONS", "ENTRY_SCHEMA", "RECIPE_FILE_SCHEMA", "RUNNER_KEYS", "entry_schema_for"]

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

#: Activation names a recipe may give (``policy_kwargs.activation_fn``) and their ``torch.nn`` classes.
ACTIVATIONS = {"relu": "ReLU", "tanh": "Tanh", "elu": "ELU", "leaky_relu": "LeakyReLU", "gelu": "GELU",
               "silu": "SiLU"}

_SCHEDULE = {
    "if": {"type": "object"},
    "then": {"properties": {"schedule": {"enum": ["linear"]}, "initial": NUMBER, "final": NUMBER},
             "required": ["schedule", "initial"], "additionalProperties": False},
    "else": {"type": ["integer", "number", "null"], "x-expect": "a number or {schedule: linear, initial: x}"},
}

_PROPERTIES: dict[str, Any] = {
    "algo": {"type": "string"},
    "n_timesteps": COUNT,
    "n_envs": COUNT,
    "eval_freq": COUNT,
    "eval_episodes": COUNT,
    "checkpoint_freq": COUNT,
    "normalize": {"if": {"type": "object"},
                  "then": {"properties": {"norm_obs": FLAG, "norm_reward": FLAG, "clip_obs": NUMBER,
                                          "clip_reward": NUMBER, "gamma": NUMBER, "epsilon": NUMBER},
                           "additionalProperties": False},
                  "else": {"type": ["boolean", "null"], "x-expect": "true/false or a mapping"}},
    "env_kwargs": {"type": ["object", "null"]},
    "vec_env": {"enum": ["dummy", "subproc"]},
    "adversary": {"type": ["object", "null"], "x-expect": "a mapping (attack, budget, ...) or null"},
    "max_cpu_s": {"type": ["integer", "number", "null"]},
    "init_from": {"type": ["string", "null"], "x-expect": "a model path or zoo:NAME"},
    "prev_action": FLAG,
    "policy_kwargs": {"type": ["object", "null"], "properties": {"activation_fn": {"enum": sorted(ACTIVATIONS)}}},
    "learning_rate": _SCHEDULE,
    "clip_range": _SCHEDULE,
    "clip_range_vf": _SCHEDULE,
}
assert set(RUNNER_KEYS) <= set(_PROPERTIES)

#: One entry (``default:`` or an env id's): the keys above are typed; the algorithm's own keys pass here and are
#: checked against its constructor once it is known (``entry_schema_for``).
ENTRY_SCHEMA: dict[str, Any] = {"type": ["object", "null"], "x-expect": "a mapping of hyperparameters",
                                "properties": _PROPERTIES}

RECIPE_FILE_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "type": "object",
    "x-expect": "a mapping of env id -> hyperparameters",
    "additionalProperties": ENTRY_SCHEMA,
}


def entry_schema_for(algo_keys: set[str], algo_name: str) -> dict[str, Any]:
    """A resolved entry for one algorithm: the runner's keys and ``algo_keys`` (its constructor's), no others."""
    keys = sorted({*RUNNER_KEYS, "policy_kwargs", *algo_keys})
    props = {k: _PROPERTIES.get(k, {}) for k in keys}
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "type": "object",
            "properties": props, "additionalProperties": False,
            "x-unknown": f"it is neither a runner option ({', '.join(sorted(RUNNER_KEYS))}) nor an argument of "
                         f"{algo_name}; remove or rename it"}
