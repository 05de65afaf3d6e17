"""``load_untrusted``: a submitted SB3 ``.zip`` -> a Victim, without unpickling anything.

``PPO.load`` runs cloudpickle on the ``":serialized:"`` fields of the zip's ``data`` (the policy class, the
spaces, schedules, ``policy_kwargs`` when it holds a class) and ``VecNormalize.load`` is ``pickle.load``:
either runs whatever code the file's author put there. The safe path trusts only data:

1. the zip is read into memory under size caps (:mod:`robust_rl.security.safe_zip`), never extracted;
2. ``data`` is parsed as plain JSON; only plain values are read (the plain parts of ``policy_kwargs`` that
   SB3 writes beside the pickle, ``use_sde``); no ``":serialized:"`` string is ever decoded;
3. the policy class is ours, chosen by ``algo`` and built from the env's own spaces (gymnasium, spaces
   only): PPO/A2C ``ActorCriticPolicy``, SAC ``SACPolicy``, TD3/DDPG ``TD3Policy``, DDQN ``NAFPolicy``;
   ``net_arch`` from the plain ``policy_kwargs`` or the algorithm's default, the activation from an
   allow-list; any other architecture keyword is refused by name;
4. ``policy.pth`` (itself a zip: torch.save's archive) is read record by record under the same kind of
   caps (:data:`WEIGHT_LIMITS`), because torch's own zip reader inflates a deflated record with none: a 2 MB
   file made it allocate 2.3 GB. The records are written again, stored, into a fresh archive that only then
   goes to ``torch.load(..., weights_only=True)`` (tensors only), so torch never reads a byte of the
   submitted archive's structure; loaded with ``load_state_dict(strict=True)`` after a key/shape comparison;
5. observation statistics only as ``.npz`` (:mod:`robust_rl.security.safe_stats`).

A memory agent (trained on ``robust_rl.envs.prev_action.PrevActionEnv``: the observation, then the previous
executed action) is loaded with ``prev_action=True``: its policy, the stored-shape check and the statistics'
expected shape use that wrapper's observation space, and the victim's ``obs_pipeline`` wraps every env it runs
on. Without the flag a zip whose stored observation is the env's plus the action's width is refused in one
line that names the flag, and a plain zip with it is refused too.

Anything that cannot be loaded this way is refused with a one-line ValueError; there is no fallback to
unpickling. The victim is the same class ``load_agent`` gives, over a small model-like shim.
"""

from __future__ import annotations

import math
from pathlib import Path

import gymnasium as gym
import torch
from torch import nn

from robust_rl.agents.registry import canonical_algo
from robust_rl.agents.victims import CriticVictim, GaussianPolicyVictim, NAFVictim, Victim
from robust_rl.algos.naf_policy import NAF_POLICY_MODULES
from robust_rl.errors import UserError, short
from robust_rl.io import sha256_file
from robust_rl.security.safe_stats import normalizer_from, read_obs_stats
from robust_rl.security.safe_zip import DEFAULT_LIMITS, ZipLimits, plain_json, read_members, stored_copy

ACTIVATIONS: dict[str, type[nn.Module]] = {
    "tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU, "leaky_relu": nn.LeakyReLU, "silu": nn.SiLU,
    "gelu": nn.GELU, "selu": nn.SELU, "softplus": nn.Softplus, "sigmoid": nn.Sigmoid,
}
# SB3 writes a class it cannot put in JSON as str(cls): "<class 'torch.nn.modules.activation.ReLU'>"
_ACTIVATION_REPRS = {f"<class '{cls.__module__}.{cls.__qualname__}'>": cls for cls in ACTIVATIONS.values()}
_FLATTEN_REPR = "<class 'stable_baselines3.common.torch_layers.FlattenExtractor'>"
MAX_WIDTH, MAX_DEPTH, MAX_CRITICS = 8192, 16, 10
MAX_DATA_BYTES = 16 << 20  # SB3's data member is ~20 KB; parsing a huge JSON would cost GBs of Python objects
# policy.pth's own records: torch.save writes one per tensor plus ~7 small ones, all stored (never compressed)
WEIGHT_LIMITS = ZipLimits(max_file_bytes=256 << 20, max_members=1024, max_member_bytes=256 << 20,
                          max_total_bytes=256 << 20, max_ratio=100.0, ratio_floor=1 << 20,
                          max_directory_bytes=1 << 20)

# net_arch when policy_kwargs has none: the policy classes' own defaults (for the parameter-count check)
_DEFAULT_ARCH = {"ppo": [64, 64], "a2c": [64, 64], "sac": [256, 256], "td3": [400, 300], "ddpg": [400, 300],
                 "ddqn": [256, 256]}
_BOOL_KEYS = {"use_sde", "full_std", "use_expln", "squash_output", "share_features_extractor", "normalize_images"}
_IGNORED_KEYS = {"log_std_init", "ortho_init", "optimizer_class", "optimizer_kwargs"}  # initialisation/training only
_ALGO_KEYS = {
    "ac": {"net_arch", "activation_fn", "use_sde", "full_std", "use_expln", "squash_output",
           "share_features_extractor", "normalize_images", "features_extractor_class", "features_extractor_kwargs"},
    "sac": {"net_arch", "activation_fn", "use_sde", "use_expln", "clip_mean", "n_critics",
            "share_features_extractor", "normalize_images", "features_extractor_class", "features_extractor_kwargs"},
    "td3": {"net_arch", "activation_fn", "n_critics", "share_features_extractor", "normalize_images",
            "features_extractor_class", "features_extractor_kwargs"},
    "ddqn": {"net_arch", "activation_fn", "diag_activation", "log_diag_clip", "normalize_images",
             "features_extractor_class", "features_extractor_kwargs"},
}
_FAMILY = {"ppo": "ac", "a2c": "ac", "sac": "sac", "td3": "td3", "ddpg": "td3", "ddqn": "ddqn"}
_POLICY_MODULES = {"stable_baselines3.common.policies": ("ppo", "a2c"), "stable_baselines3.sac.policies": ("sac",),
                   "stable_baselines3.td3.policies": ("td3", "ddpg"), **{m: ("ddqn",) for m in NAF_POLICY_MODULES}}


class FrozenOptimizer:
    """Stands in for the optimizer every SB3 policy builds: a submission is evaluated, never trained (and
    torch's Optimizer.__init__ imports torch._dynamo, 10-20 s cold on this machine, in every sandbox child)."""

    def __init__(self, params, lr=None, **kwargs):
        self.param_groups: list = []

    def zero_grad(self, set_to_none: bool = True) -> None:
        pass

    def step(self, closure=None):
        raise RuntimeError("an untrusted submission is frozen: it has no optimizer")

    def state_dict(self) -> dict:
        return {}


class UntrustedModel:
    """What a Victim wraps: our own policy holding the submitted weights, and the env's spaces."""

    def __init__(self, policy, *, algo: str, observation_space: gym.spaces.Box, action_space: gym.spaces.Box,
                 gamma: float = 0.99, reward_scale: float = 1.0):
        self.policy = policy
        self.algo = algo
        self.gamma = float(gamma)  # the critic's discount (the planning attack's bootstrap uses it)
        self.reward_scale = float(reward_scale)  # NAF: Q values are in reward_scale units
        self.observation_space = observation_space
        self.action_space = action_space
        self.device = torch.device("cpu")

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = False):
        return self.policy.predict(observation, state, episode_start, deterministic)


def _plain_float(data: dict, key: str, default: float, path: Path, *, low: float, high: float | None) -> float:
    """A plain number of the zip's ``data`` (``gamma``, NAF's ``reward_scale``), or ``default`` if absent;
    ValueError (one line) for a value that is not a finite number in (low, high]."""
    value = data.get(key)
    if value is None:
        return float(default)
    number = _finite(value)
    if number is None or not number > low or (high is not None and number > high):
        bound = f"({low:g}, {high:g}]" if high is not None else f"> {low:g}"
        raise UserError(f"{str(path)!r}: data field {key!r} is {short(value, 40)}, not a number {bound}; submit the "
                        "file model.save wrote")
    return number


def _finite(value) -> float | None:
    """``value`` as a finite float, or None for anything else (a bool, a string, inf, a 400-digit integer)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    try:
        number = float(value)
    except OverflowError:  # an int too large for a float
        return None
    return number if math.isfinite(number) else None


def _plain(value):
    """The plain-JSON parts of a stored value: a dict SB3 serialised with cloudpickle loses its pickle."""
    if isinstance(value, dict):
        return {k: v for k, v in value.items() if k not in (":serialized:", ":type:")}
    return value


def env_spaces(env_id: str, *, prev_action: bool = False) -> tuple[gym.spaces.Box, gym.spaces.Box]:
    """(observation_space, action_space) of ``env_id``, from a gymnasium env made and closed at once.

    ``prev_action``: the observation space of ``PrevActionEnv`` around it (the observation's bounds, then the
    action's), what a memory agent observes."""
    obs_space, act_space, wide = _spaces_of(env_id, prev_action)
    return (wide if prev_action else obs_space), act_space


def _spaces_of(env_id: str, prev_action: bool) -> tuple[gym.spaces.Box, gym.spaces.Box, gym.spaces.Box | None]:
    """The env's (observation, action) spaces and, with ``prev_action``, ``PrevActionEnv``'s observation."""
    from robust_rl.envs.registry import check_env_id

    check_env_id(env_id)
    try:
        env = gym.make(env_id)
    except gym.error.Error as exc:
        raise UserError(f"cannot make env {env_id!r} ({type(exc).__name__}); pass a registered env id") from None
    try:
        obs_space, act_space = env.observation_space, env.action_space
        if not isinstance(act_space, gym.spaces.Box) or not isinstance(obs_space, gym.spaces.Box):
            raise UserError(f"{env_id} has {type(obs_space).__name__} observations and {type(act_space).__name__} "
                            "actions; untrusted loading supports Box observations and Box actions only")
        if not prev_action:
            return obs_space, act_space, None
        from robust_rl.envs.prev_action import PrevActionEnv

        return obs_space, act_space, PrevActionEnv(env).observation_space
    finally:
        env.close()


def _stored_shape(data: dict, key: str) -> tuple[int, ...] | None:
    """The plain ``_shape`` SB3 writes beside a stored space, or None when there is none."""
    shape = _plain(data.get(key)).get("_shape") if isinstance(data.get(key), dict) else None
    if isinstance(shape, list) and all(isinstance(n, int) for n in shape):
        return tuple(shape)
    return None


def _check_memory(data: dict, env_obs, act_space, env_id: str, path: Path, prev_action: bool) -> None:
    """Refuse, in one line naming the flag, a memory zip loaded without ``prev_action`` (its stored observation
    is the env's plus the action's width) and a plain zip (the env's own observation) loaded with it."""
    stored = _stored_shape(data, "observation_space")
    if stored is None or len(env_obs.shape) != 1:
        return
    width, act_dim = env_obs.shape[0], gym.spaces.flatdim(act_space)
    if not prev_action and stored == (width + act_dim,):
        raise UserError(f"{str(path)!r} was saved with observation space of shape {stored}: {env_id}'s {env_obs.shape} "
                        f"plus its {act_dim} action dims, a memory agent that sees the previous executed action; "
                        "pass --prev-action (prev_action=True)")
    if prev_action and stored == env_obs.shape:
        raise UserError(f"{str(path)!r} was saved with observation space of shape {stored}, {env_id}'s own, so it "
                        "is not a memory agent (which sees the previous executed action too); drop --prev-action "
                        "(prev_action=False)")


def _check_stored_shapes(data: dict, obs_space, act_space, env_id: str, path: Path,
                         prev_action: bool = False) -> None:
    for key, space in (("observation_space", obs_space), ("action_space", act_space)):
        shape = _stored_shape(data, key)
        if shape is not None and shape != space.shape:
            seen = f"{env_id} with the previous action appended" if prev_action and key == "observation_space" \
                else env_id
            raise UserError(f"{str(path)!r} was saved with {key.replace('_', ' ')} of shape {short(shape)} but "
                            f"{seen} has {space.shape}; submit it to the env it was trained on")


def _check_algo(data: dict, algo: str, path: Path) -> None:
    module = _plain(data.get("policy_class"))
    module = module.get("__module__") if isinstance(module, dict) else None
    algos = _POLICY_MODULES.get(module) if isinstance(module, str) else None
    if algos is not None and algo not in algos:
        raise UserError(f"{str(path)!r} holds a {module} policy, saved by {' or '.join(algos)}, not {algo}; "
                         f"pass --algo {algos[0]}")


def _layers(value, where: str, path: Path) -> list[int]:
    if not isinstance(value, list) or len(value) > MAX_DEPTH or not all(
            isinstance(n, int) and not isinstance(n, bool) and 1 <= n <= MAX_WIDTH for n in value):
        raise UserError(f"{str(path)!r}: {where} must be a list of at most {MAX_DEPTH} layer sizes in "
                         f"1..{MAX_WIDTH}, got {str(value)[:80]}")
    return list(value)


def _net_arch(value, family: str, path: Path):
    if isinstance(value, list) and len(value) == 1 and isinstance(value[0], dict):  # SB3 < 1.8 layout
        value = value[0]
    if isinstance(value, dict) and family != "ddqn":
        allowed = {"pi", "vf"} if family == "ac" else {"pi", "qf"}
        unknown = sorted(set(value) - allowed)
        if unknown:
            raise UserError(f"{str(path)!r}: net_arch has unknown keys {short(unknown)}; use {sorted(allowed)}")
        return {k: _layers(v, f"net_arch[{k!r}]", path) for k, v in value.items()}
    return _layers(value, "net_arch", path)


def policy_kwargs_from(data: dict, algo: str, path: Path) -> dict:
    """Keyword arguments for our policy class from the plain parts of the stored ``policy_kwargs``."""
    stored = data.get("policy_kwargs") or {}
    if isinstance(stored, dict) and stored.get(":type:", "<class 'dict'>") != "<class 'dict'>":
        raise UserError(f"{str(path)!r}: policy_kwargs is a {short(stored.get(':type:'), 60)}, not a dict; "
                        "save the model with model.save(path)")
    if not isinstance(stored, dict):
        raise UserError(f"{str(path)!r}: policy_kwargs is not a JSON object; save the model with model.save(path)")
    stored = _plain(stored)
    stored.pop("device", None)  # SB3's load drops it too
    family = _FAMILY[algo]
    unknown = sorted(set(stored) - _ALGO_KEYS[family] - _IGNORED_KEYS)
    if unknown:
        raise UserError(f"{str(path)!r}: policy_kwargs key {short(unknown[0], 60)} is not supported for untrusted "
                        f"{algo} models (supported: {', '.join(sorted(_ALGO_KEYS[family]))})")
    kwargs: dict = {}
    for key, value in stored.items():
        if key in _IGNORED_KEYS:
            continue
        if key == "net_arch":
            kwargs[key] = _net_arch(value, family, path)
        elif key == "activation_fn":
            cls = (_ACTIVATION_REPRS.get(value) or ACTIVATIONS.get(value.lower())) if isinstance(value, str) else None
            if cls is None:
                raise UserError(f"{str(path)!r}: activation {str(value)[:80]!r} is not allowed for untrusted models; "
                                 f"use one of {', '.join(ACTIVATIONS)}")
            kwargs[key] = cls
        elif key in _BOOL_KEYS:
            if not isinstance(value, bool):
                raise UserError(f"{str(path)!r}: policy_kwargs {key!r} must be true or false, got {str(value)[:40]!r}")
            kwargs[key] = value
        elif key == "n_critics":
            if not isinstance(value, int) or isinstance(value, bool) or not 1 <= value <= MAX_CRITICS:
                raise UserError(f"{str(path)!r}: n_critics must be an int in 1..{MAX_CRITICS}, got {short(value, 40)}")
            kwargs[key] = value
        elif key in ("clip_mean", "log_diag_clip"):
            number = _finite(value)
            if number is None or not number > 0:
                raise UserError(f"{str(path)!r}: {key} must be a finite number > 0, got {short(value, 40)}")
            kwargs[key] = number
        elif key == "diag_activation":
            if value not in ("exp", "softplus"):
                raise UserError(f"{str(path)!r}: diag_activation must be 'exp' or 'softplus', got {str(value)[:40]!r}")
            kwargs[key] = value
        elif key == "features_extractor_class":
            if value not in (_FLATTEN_REPR, "FlattenExtractor"):
                raise UserError(f"{str(path)!r}: features extractor {str(value)[:80]!r} is not supported for "
                                 "untrusted models; only MlpPolicy's FlattenExtractor is")
        elif key == "features_extractor_kwargs":
            if value not in (None, {}):
                raise UserError(f"{str(path)!r}: features_extractor_kwargs must be empty for untrusted models")
    if family in ("ac", "sac") and "use_sde" not in kwargs:
        use_sde = data.get("use_sde", False)
        if not isinstance(use_sde, bool):
            raise UserError(f"{str(path)!r}: use_sde must be true or false, got {str(use_sde)[:40]!r}")
        kwargs["use_sde"] = use_sde
    if algo == "ddpg":
        kwargs.setdefault("n_critics", 1)  # what DDPG.__init__ does
    return kwargs


def _weights(raw: bytes, path: Path, limits: ZipLimits = WEIGHT_LIMITS) -> dict[str, torch.Tensor]:
    where = f"{str(path)!r}: 'policy.pth'"
    if raw[:4] != b"PK\x03\x04":
        raise UserError(f"{where} is not the zip archive torch.save writes (a bare pickle or torch's legacy format "
                        "is not read, not even with weights_only=True); untrusted weights are never unpickled: "
                        "save the model with model.save(path)")
    archive = stored_copy(raw, where=where, limits=limits)  # torch reads only the archive we wrote
    del raw  # the caller popped it: the submitted bytes are no longer held
    try:
        state = torch.load(archive, map_location="cpu", weights_only=True)
    except Exception as exc:  # UnpicklingError for anything but tensors, RuntimeError for a corrupt file
        raise UserError(f"{str(path)!r}: 'policy.pth' is not a plain file of tensors (torch.load with "
                         f"weights_only=True refuses it: {type(exc).__name__}); untrusted weights are never "
                         "unpickled: save the model with model.save(path)") from None
    if not isinstance(state, dict) or not all(isinstance(k, str) and isinstance(v, torch.Tensor)
                                              for k, v in state.items()):
        raise UserError(f"{str(path)!r}: 'policy.pth' is not a state dict of tensors; save the model with "
                         "model.save(path)")
    for key, tensor in state.items():
        if tensor.layout != torch.strided or tensor.device.type != "cpu":
            raise UserError(f"{str(path)!r}: weight {short(key, 60)} is a {tensor.layout} tensor on {tensor.device}; "
                             "submit dense weights (model.save writes them)")
        if not tensor.is_floating_point():
            raise UserError(f"{str(path)!r}: weight {short(key, 60)} has dtype {tensor.dtype}, not floating point")
        if not bool(torch.isfinite(tensor).all()):
            raise UserError(f"{str(path)!r}: weight {short(key, 60)} holds NaN or inf; submit a model with finite "
                             "weights")
    return state


def _mlp_weights(n_in: int, arch: list[int]) -> int:
    sizes = [n_in, *arch]
    return sum(a * b for a, b in zip(sizes[:-1], sizes[1:]))


def _min_params(algo: str, kwargs: dict, obs_dim: int, act_dim: int) -> int:
    """A lower bound on the policy's parameter count (checked against policy.pth before building)."""
    arch = kwargs.get("net_arch", _DEFAULT_ARCH[algo])
    family = _FAMILY[algo]
    if family == "ddqn":
        return _mlp_weights(obs_dim, arch)
    second = "vf" if family == "ac" else "qf"
    pi = arch.get("pi", []) if isinstance(arch, dict) else arch
    other = arch.get(second, []) if isinstance(arch, dict) else arch
    if family == "ac":
        return _mlp_weights(obs_dim, pi) + _mlp_weights(obs_dim, other)
    return _mlp_weights(obs_dim, pi) + kwargs.get("n_critics", 2) * _mlp_weights(obs_dim + act_dim, other)


def build_policy(algo: str, kwargs: dict, obs_space, act_space) -> nn.Module:
    """Our own policy class for ``algo``, built from the env's spaces."""
    if _FAMILY[algo] == "ac":
        from stable_baselines3.common.policies import ActorCriticPolicy as cls

        kwargs = {**kwargs, "ortho_init": False}  # initialisation is overwritten by the weights
    elif algo == "sac":
        from stable_baselines3.sac.policies import SACPolicy as cls
    elif algo in ("td3", "ddpg"):
        from stable_baselines3.td3.policies import TD3Policy as cls
    else:
        from robust_rl.algos.naf_policy import NAFPolicy as cls
    try:
        return cls(obs_space, act_space, lambda _progress: 0.0, optimizer_class=FrozenOptimizer, **kwargs)
    except Exception as exc:  # whatever the policy class says about the (validated) plain kwargs
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise UserError(f"cannot build a {algo} policy from the stored policy_kwargs ({msg[:120]}); "
                         "submit a model saved with a standard MlpPolicy") from None


def _load_into(policy: nn.Module, state: dict[str, torch.Tensor], path: Path) -> None:
    own = policy.state_dict()
    missing = [k for k in own if k not in state]
    unexpected = [k for k in state if k not in own]
    wrong = [f"{k} {tuple(state[k].shape)} vs {tuple(v.shape)}" for k, v in own.items()
             if k in state and state[k].shape != v.shape]
    if missing or unexpected or wrong:
        parts = ([f"missing {', '.join(missing[:3])}"] if missing else []) + \
                ([f"unexpected {', '.join(short(k, 60) for k in unexpected[:3])}"] if unexpected else []) + \
                ([f"shape {'; '.join(wrong[:3])}"] if wrong else [])
        raise UserError(f"{str(path)!r}: the weights do not fit the architecture of its plain policy_kwargs "
                         f"({' | '.join(parts)}); check --algo and --env")
    policy.load_state_dict(state, strict=True)


def load_untrusted(model_path: str | Path, *, env_id: str, algo: str, obs_norm: str | Path | None = None,
                   surrogate: str | None = None, limits: ZipLimits = DEFAULT_LIMITS,
                   weight_limits: ZipLimits = WEIGHT_LIMITS, name: str | None = None,
                   prev_action: bool = False) -> Victim:
    """Load a submitted SB3 ``.zip`` as a Victim without unpickling anything (see the module docstring).

    model_path: the ``.zip`` model.save wrote. env_id: the track's env (its spaces build the policy).
    algo: ppo, a2c, sac, td3, ddpg or ddqn. obs_norm: an ``.npz`` of observation statistics (arrays ``mean``,
    ``var``, scalars ``clip_obs``, ``epsilon``), e.g. from ``convert_stats``. limits: the caps on the zip;
    weight_limits: those on policy.pth's own records. prev_action: a memory agent, trained seeing the previous
    executed action (``PrevActionEnv``): the policy and the statistics are built for that observation, and the
    victim's ``obs_pipeline`` is ``PrevActionPipeline``, so every env it runs on appends the action. Raises
    ValueError (one line; a UserError for the caps) for anything it cannot load this way, including a memory
    zip without ``prev_action`` and a plain zip with it.
    """
    path = Path(model_path)
    algo = canonical_algo(algo)
    members = read_members(path, ("data", "policy.pth"), limits=limits)
    if len(members["data"]) > MAX_DATA_BYTES:
        raise UserError(f"{str(path)!r}: member 'data' is {len(members['data'])} bytes, over the "
                         f"{MAX_DATA_BYTES >> 20} MiB cap; submit the file model.save wrote")
    data = plain_json(members["data"], path)
    _check_algo(data, algo, path)
    prev_action = bool(prev_action)
    env_obs, act_space, wide = _spaces_of(env_id, prev_action)
    _check_memory(data, env_obs, act_space, env_id, path, prev_action)
    obs_space = wide if prev_action else env_obs
    _check_stored_shapes(data, obs_space, act_space, env_id, path, prev_action)
    kwargs = policy_kwargs_from(data, algo, path)
    state = _weights(members.pop("policy.pth"), path, weight_limits)
    held = sum(t.numel() for t in state.values())
    need = _min_params(algo, kwargs, gym.spaces.flatdim(obs_space), gym.spaces.flatdim(act_space))
    if need > held:
        raise UserError(f"{str(path)!r}: its plain policy_kwargs (net_arch {kwargs.get('net_arch', 'default')}) "
                         f"need at least {need} weights but policy.pth holds {held}; check --algo and --env")
    with torch.random.fork_rng(devices=[]):  # building initialises weights from torch's global RNG
        policy = build_policy(algo, kwargs, obs_space, act_space)
    _load_into(policy, state, path)
    stats = read_obs_stats(obs_norm, obs_space.shape) if obs_norm is not None else None
    normalizer = None if stats is None else normalizer_from(stats)
    victim_cls = {"ac": GaussianPolicyVictim, "ddqn": NAFVictim}.get(_FAMILY[algo], CriticVictim)
    model = UntrustedModel(policy, algo=algo, observation_space=obs_space, action_space=act_space,
                           gamma=_plain_float(data, "gamma", 0.99, path, low=0.0, high=1.0),
                           reward_scale=_plain_float(data, "reward_scale", 1.0, path, low=0.0, high=None))
    victim = victim_cls(model, algo=algo, normalizer=normalizer, surrogate=surrogate,
                        name=name or (path.stem if path.stem != "model" else path.parent.name))
    victim.path = path
    victim.prev_action = prev_action
    if prev_action:  # a memory agent: every env it is evaluated or attacked on appends the previous action
        from robust_rl.envs.prev_action import PrevActionPipeline

        victim.obs_pipeline = PrevActionPipeline(victim.obs_pipeline)
    victim.vecnormalize_path = None
    victim.reward_scale = None if stats is None else stats["reward_std"]  # the critic's reward units
    victim.obs_norm_path = Path(obs_norm) if obs_norm is not None else None
    victim.model_sha256 = sha256_file(path)
    victim.obs_norm_sha256 = sha256_file(obs_norm) if obs_norm is not None else None
    return victim


__all__ = ["ACTIVATIONS", "WEIGHT_LIMITS", "FrozenOptimizer", "UntrustedModel", "build_policy", "env_spaces",
           "load_untrusted", "policy_kwargs_from", "sha256_file"]
