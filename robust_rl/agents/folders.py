"""Agent folders as they lie on disk: rl-baselines3-zoo run folders and Hub downloads.

rl-zoo run folder (``logs/<algo>/<EnvId>_<N>/``)::

    <EnvId>.zip   best_model.zip (optional)
    <EnvId>/args.yml  <EnvId>/config.yml  <EnvId>/vecnormalize.pkl (when trained with normalize)

Hub download (``<algo>-<EnvId>/`` as ``rl_zoo3.push_to_hub`` lays it out)::

    <algo>-<EnvId>.zip  config.yml  args.yml  env_kwargs.yml  vec_normalize.pkl (when normalised)

rl_zoo3 writes its YAML with ``yaml.dump`` of an ``OrderedDict``; every YAML file of a folder is read by
:func:`robust_rl.safe_yaml.safe_yaml_load` (that tag and safe YAML, under size, depth and alias caps).
``inspect_agent`` reads what the folder says (algo, env id, env_kwargs, normalisation, wrappers, frame
stacking) as rl_zoo3's ``enjoy.py`` and ``create_test_env`` use it, and names the files it expects.

An rl-zoo logs root (``logs/``, rl_zoo3's ``-f``) holds one such run folder per experiment; finding one in it
is :mod:`robust_rl.agents.zoo_logs`.

A folder may come from anyone (a Hub download), so every file it names must lie in it once symlinks are
resolved (a link to ``~/.ssh/id_rsa`` is refused before it is read, so no error can quote it), values are
quoted only as short prefixes, ``frame_stack`` is capped, and ``env_kwargs`` must be keyword arguments the
env's constructor takes, of the type of its defaults, never ``max_episode_steps`` (which would silently shorten
every episode) nor what the evaluation sets itself.
"""

from __future__ import annotations

import ast
import inspect
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from robust_rl.agents.registry import ALGO_NAMES
from robust_rl.agents.zoo_logs import _env_from_run_name
from robust_rl.errors import UserError, short
from robust_rl.safe_yaml import ORDERED_DICT_TAG, safe_yaml_load  # noqa: F401 (re-exported)

# Wrappers the evaluation reproduces (by the names rl-zoo configs use for them).
TIME_FEATURE_NAMES = ("sb3_contrib.common.wrappers.TimeFeatureWrapper",
                      "sb3_contrib.common.wrappers.time_feature.TimeFeatureWrapper",
                      "rl_zoo3.wrappers.TimeFeatureWrapper", "utils.wrappers.TimeFeatureWrapper")
# Config keys that change what the policy sees at test time; anything not listed here is training-only.
_UNSUPPORTED_KEYS = ("vec_env_wrapper",)
MAX_FRAME_STACK = 64  # rl-zoo stacks 2-4 frames; a huge k would allocate k copies of every observation
# env_kwargs the folder may not set: gymnasium.make's own (the time limit, checkers) and what the evaluation
# sets itself (robust_rl.envs.make_env's seed and snapshot, the render mode).
TIME_LIMIT_KEYS = ("max_episode_steps",)
EVALUATION_KEYS = ("autoreset", "apply_api_compatibility", "disable_env_checker", "render_mode", "seed", "snapshot")


def own_file(root: Path, path: Path) -> Path:
    """``path`` if it lies in the folder ``root`` once symlinks are resolved; a UserError otherwise, raised
    before anything reads it (so no message can quote what a link points to)."""
    try:
        inside = path.resolve().is_relative_to(root.resolve())
    except (OSError, RuntimeError):  # a symlink loop
        inside = False
    if not inside:
        raise UserError(f"{str(path)!r} is a symlink that leaves the agent folder {str(root)!r}; an agent folder's "
                        "files must lie in it: copy the file in (cp -L) instead of linking it")
    return path


def _yaml_file(root: Path, path: Path | None) -> Any:
    """The YAML file ``path`` of the folder ``root`` ({} if absent)."""
    if path is None or not (path.is_file() or path.is_symlink()):
        return {}
    own_file(root, path)
    return safe_yaml_load(path) if path.is_file() else {}


def _literal_kwargs(text: str, what: str, path: Path) -> dict:
    """``"{'norm_obs': True}"`` or ``"dict(norm_obs=True)"`` -> dict, without eval."""
    try:
        tree = ast.parse(text.strip(), mode="eval").body
        if isinstance(tree, ast.Call) and isinstance(tree.func, ast.Name) and tree.func.id == "dict" \
                and not tree.args:
            return {kw.arg: ast.literal_eval(kw.value) for kw in tree.keywords}
        value = ast.literal_eval(tree)
    except (SyntaxError, ValueError, TypeError, MemoryError, RecursionError):  # MemoryError: the parser's stack
        value = None
    if not isinstance(value, dict):
        raise UserError(f"{what} {short(text)} in {str(path)!r} is not a literal dict; write it as "
                         "\"{'norm_obs': True, 'norm_reward': False}\"")
    return value


def normalize_kwargs(value: Any, path: Path) -> dict | None:
    """rl-zoo's ``normalize`` entry -> VecNormalize kwargs, or None when not normalised (as rl_zoo3 reads it)."""
    if value is None or value is False:
        return None
    if value is True:
        return {"norm_obs": True, "norm_reward": False}
    if isinstance(value, str):
        value = _literal_kwargs(value, "normalize", path)
    if not isinstance(value, dict):
        raise UserError(f"normalize: {short(value)} in {str(path)!r}; expected true/false or a dict of VecNormalize "
                         "options")
    return dict(value)


def parse_wrappers(value: Any, path: Path) -> tuple[tuple[str, dict], ...]:
    """rl-zoo's ``env_wrapper`` (a name, a {name: kwargs} dict, or a list of either) -> ((name, kwargs), ...)."""
    if value is None:
        return ()
    items = value if isinstance(value, list) else [value]
    out = []
    for item in items:
        if isinstance(item, dict) and len(item) == 1:
            name, kwargs = next(iter(item.items()))
            kwargs = kwargs or {}
        else:
            name, kwargs = item, {}
        if not isinstance(name, str) or not isinstance(kwargs, dict):
            raise UserError(f"env_wrapper entry {short(item)} in {str(path)!r} is neither a wrapper name nor "
                             "{name: kwargs}")
        out.append((name, dict(kwargs)))
    return tuple(out)


@dataclass(frozen=True)
class AgentFolder:
    """What an agent's folder says. ``stats`` is where its VecNormalize statistics must be when
    ``normalize`` is set (obs normalisation); ``config`` is the file that said so."""

    kind: str  # "rl-zoo", "hub" or "plain"
    model: Path
    algo: str | None = None
    env_id: str | None = None
    env_kwargs: dict = field(default_factory=dict)
    normalize: dict | None = None
    stats: Path | None = None
    wrappers: tuple[tuple[str, dict], ...] = ()
    frame_stack: int = 0
    config: Path | None = None

    @property
    def needs_stats(self) -> bool:
        return self.normalize is not None and bool(self.normalize.get("norm_obs", True))

    def time_feature(self) -> dict | None:
        """TimeFeatureWrapper kwargs if the config names it; ValueError naming any other wrapper."""
        found = None
        for name, kwargs in self.wrappers:
            if name in TIME_FEATURE_NAMES or name == "TimeFeatureWrapper":
                unknown = set(kwargs) - {"max_steps", "test_mode"}
                if unknown:
                    raise UserError(f"TimeFeatureWrapper options {short(sorted(map(str, unknown)))} in "
                                    f"{str(self.config)!r} are "
                                     "not supported (max_steps, test_mode are)")
                found = dict(kwargs)
            else:
                raise UserError(f"{str(self.config)!r} names env wrapper {short(name)}, which the evaluation does not "
                                 f"reproduce (supported: sb3_contrib's TimeFeatureWrapper, frame_stack); evaluating "
                                 "without it would give a wrong number")
        if found is not None and len(self.wrappers) > 1:
            raise UserError(f"{str(self.config)!r} names several env wrappers; only TimeFeatureWrapper alone is "
                             "supported")
        return found


def _read_config(root: Path, config: Path | None, args: Path | None, env_kwargs_file: Path | None) -> dict[str, Any]:
    hyper = _yaml_file(root, config)
    if not isinstance(hyper, dict):
        raise UserError(f"{str(config)!r} does not hold a mapping of hyperparameters; is it rl-zoo's config.yml?")
    saved = _yaml_file(root, args)
    if not isinstance(saved, dict):
        raise UserError(f"{str(args)!r} does not hold a mapping of arguments; is it rl-zoo's args.yml?")
    where = config if config is not None and config.is_file() else args
    env_kwargs, source = hyper.get("env_kwargs") or {}, where
    if saved.get("env_kwargs") is not None:  # enjoy.py: args.yml's env_kwargs win
        env_kwargs, source = saved["env_kwargs"], args
    from_file = _yaml_file(root, env_kwargs_file)
    if from_file:
        env_kwargs, source = from_file, env_kwargs_file
    if not isinstance(env_kwargs, dict):
        raise UserError(f"env_kwargs {short(env_kwargs)} in {str(source)!r} is not a mapping; write it as "
                        "{name: value} (or leave it out)")
    for key in _UNSUPPORTED_KEYS:
        if hyper.get(key):
            raise UserError(f"{str(where)!r} names {key} {short(hyper[key])}, which the evaluation does not "
                            "reproduce; evaluating without it would give a wrong number")
    frame_stack = hyper.get("frame_stack") or 0
    if isinstance(frame_stack, bool) or not isinstance(frame_stack, int) or not 0 <= frame_stack <= MAX_FRAME_STACK:
        raise UserError(f"frame_stack {short(frame_stack)} in {str(where)!r} must be an integer in "
                        f"0..{MAX_FRAME_STACK}; write the number of frames the agent was trained with")
    for key in ("algo", "env"):
        if saved.get(key) is not None and not isinstance(saved[key], str):
            raise UserError(f"{key} {short(saved[key])} in {str(args)!r} is not a name; write it as rl_zoo3 does "
                            "(e.g. algo: ppo, env: Hopper-v5)")
    return {"algo": saved.get("algo"), "env_id": saved.get("env"), "env_kwargs": dict(env_kwargs),
            "env_kwargs_source": source,
            "normalize": normalize_kwargs(hyper.get("normalize"), where) if where is not None else None,
            "wrappers": parse_wrappers(hyper.get("env_wrapper"), where), "frame_stack": frame_stack,
            "config": where}


def _constructor_params(env_id: str) -> dict[str, Any] | None:
    """The keyword arguments ``gymnasium.make(env_id, ...)`` passes on to the env, with their defaults (the
    registered kwargs win); None when the env is unknown or takes ``**kwargs`` we cannot see through. A class's
    ``**kwargs`` are followed up its bases (HopperEnv -> MujocoEnv), taking only the bases' optional ones."""
    import gymnasium as gym
    from gymnasium.envs.registration import load_env_creator

    try:
        spec = gym.spec(env_id)
        creator = load_env_creator(spec.entry_point) if isinstance(spec.entry_point, str) else spec.entry_point
    except (gym.error.Error, ImportError, AttributeError, ValueError):
        return None
    params: dict[str, Any] = {}
    chain = [c for c in creator.__mro__ if "__init__" in vars(c)] if inspect.isclass(creator) else [creator]
    for depth, fn in enumerate(chain):
        try:
            signature = inspect.signature(fn.__init__ if inspect.isclass(fn) else fn)
        except (TypeError, ValueError):
            return None
        for name, param in signature.parameters.items():
            if name != "self" and param.kind in (param.POSITIONAL_OR_KEYWORD, param.KEYWORD_ONLY) \
                    and (depth == 0 or param.default is not param.empty):
                params.setdefault(name, param.default)
        if not any(p.kind == p.VAR_KEYWORD for p in signature.parameters.values()):
            return {**params, **dict(spec.kwargs)}
    return None


def _fits(value: Any, default: Any) -> bool:
    """Whether ``value`` has the type of a parameter whose default is ``default`` (unknown: any value)."""
    if isinstance(default, bool):
        return isinstance(value, bool)
    if isinstance(default, int):
        return isinstance(value, int) and not isinstance(value, bool)
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return False
        try:
            return math.isfinite(value)
        except OverflowError:  # an int too large for a float
            return False
    if isinstance(default, str):
        return isinstance(value, str)
    if isinstance(default, (tuple, list)):
        return isinstance(value, (tuple, list))
    if isinstance(default, dict):
        return isinstance(value, dict)
    return True


def check_env_kwargs(env_id: str | None, env_kwargs: dict, where: Path | None) -> dict:
    """``env_kwargs`` if the env takes them: names its constructor accepts, values of its defaults' types, and
    never the time limit nor what the evaluation sets itself. One-line UserError otherwise."""
    for key in env_kwargs:
        if not isinstance(key, str) or not key.isidentifier():
            raise UserError(f"env_kwargs key {short(key)} in {str(where)!r} is not a keyword name; fix env_kwargs")
        if key in TIME_LIMIT_KEYS:
            raise UserError(f"env_kwargs in {str(where)!r} set {key} = {short(env_kwargs[key], 40)}, which would "
                            "change every episode's time limit; remove it: the track's env sets the limit")
        if key in EVALUATION_KEYS:
            raise UserError(f"env_kwargs in {str(where)!r} set {key!r}, which the evaluation sets itself; remove it")
    params = _constructor_params(env_id) if env_id is not None else None
    if params is None:
        return env_kwargs
    for key, value in env_kwargs.items():
        if key not in params:
            known = ", ".join(k for k in params if k not in EVALUATION_KEYS)
            known = known if len(known) <= 200 else known[:197] + "..."
            raise UserError(f"env_kwargs key {short(key)} in {str(where)!r} is not an option of {env_id} (it takes "
                            f"{known}); fix or remove it")
        if not _fits(value, params[key]):
            raise UserError(f"env_kwargs {key} = {short(value, 60)} in {str(where)!r} is not a "
                            f"{type(params[key]).__name__} like {env_id}'s default {short(params[key], 40)}; "
                            "fix its type")
    return env_kwargs


def _stats_without_config(cfg: dict, config: Path, stats: Path) -> None:
    """No config.yml to say whether it normalised, but statistics lie there: use them (never drop them)."""
    if not config.is_file() and cfg["normalize"] is None and stats.is_file():
        cfg["normalize"] = {"norm_obs": True, "norm_reward": False}


def _agent_folder(kind: str, root: Path, model: Path, stats: Path, cfg: dict, algo: str | None,
                  env_id: str | None) -> AgentFolder:
    """The AgentFolder, once its model and statistics are known to lie in ``root`` and its env_kwargs fit."""
    own_file(root, model)
    if stats.is_file() or stats.is_symlink():
        own_file(root, stats)
    return AgentFolder(kind=kind, model=model, algo=algo, env_id=env_id,
                       env_kwargs=check_env_kwargs(env_id, cfg["env_kwargs"], cfg["env_kwargs_source"]),
                       normalize=cfg["normalize"], stats=stats, wrappers=cfg["wrappers"],
                       frame_stack=cfg["frame_stack"], config=cfg["config"])


def _zoo_run(folder: Path, model: Path | None, best: bool) -> AgentFolder | None:
    """``folder`` as an rl-zoo run folder (``<EnvId>_<N>/``), or None if it is not one."""
    candidates = [d for d in folder.iterdir() if d.is_dir() and ((d / "config.yml").is_file()
                                                                    or (d / "args.yml").is_file())]
    env_name = _env_from_run_name(folder.name)
    params = next((d for d in candidates if d.name == env_name), None)
    if params is None:
        params = next((d for d in candidates if (folder / f"{d.name}.zip").is_file()), None)
    if params is None and len(candidates) == 1:
        params = candidates[0]
    if params is None:
        return None
    if model is None:
        model = folder / ("best_model.zip" if best else f"{params.name}.zip")
        if not model.is_file():
            raise UserError(f"rl-zoo run folder {str(folder)!r} has no {model.name}"
                             + ("" if best else "; pass best=True / --best for best_model.zip"))
    cfg = _read_config(folder, params / "config.yml", params / "args.yml", params / "env_kwargs.yml")
    _stats_without_config(cfg, params / "config.yml", params / "vecnormalize.pkl")
    algo = cfg["algo"] or (folder.parent.name if folder.parent.name in ALGO_NAMES else None)
    return _agent_folder("rl-zoo", folder, model, params / "vecnormalize.pkl", cfg, algo, cfg["env_id"] or params.name)


def _hub_name(stem: str) -> tuple[str | None, str | None]:
    """``ppo-Hopper-v3`` -> ("ppo", "Hopper-v3") (rl_zoo3's ModelName); (None, None) for other names."""
    match = re.fullmatch(r"([A-Za-z][A-Za-z0-9_]*)-(.+-v\d+)", stem)
    return (match.group(1).lower(), match.group(2)) if match else (None, None)


def _hub(folder: Path, model: Path | None) -> AgentFolder | None:
    """``folder`` as a Hub download (config.yml / env_kwargs.yml beside ``<algo>-<EnvId>.zip``), or None."""
    if not ((folder / "config.yml").is_file() or (folder / "env_kwargs.yml").is_file()):
        return None
    if model is None:
        zips = sorted(p for p in folder.glob("*.zip") if _hub_name(p.stem)[0] is not None)
        if len(zips) != 1:
            found = ", ".join(p.name for p in zips) or "none"
            found = found if len(found) <= 120 else found[:117] + "..."
            raise UserError(f"Hub folder {str(folder)!r} should hold one <algo>-<EnvId>.zip (found {found}); "
                             "pass the model file itself")
        model = zips[0]
    cfg = _read_config(folder, folder / "config.yml", folder / "args.yml", folder / "env_kwargs.yml")
    _stats_without_config(cfg, folder / "config.yml", folder / "vec_normalize.pkl")
    algo, env = _hub_name(model.stem)
    return _agent_folder("hub", folder, model, folder / "vec_normalize.pkl", cfg, cfg["algo"] or algo,
                         cfg["env_id"] or env)


def inspect_agent(path: str | Path, *, best: bool = False) -> AgentFolder | None:
    """The rl-zoo or Hub folder that ``path`` (a folder, or a model zip inside one) belongs to; None for a
    model that lies in neither layout."""
    path = Path(path)
    if path.is_dir():
        if (path.parent / f"{path.name}.zip").is_file() and ((path / "config.yml").is_file()
                                                              or (path / "args.yml").is_file()):
            path = path.parent  # the run folder's <EnvId>/ itself: read it as its run folder
        found = _zoo_run(path, None, best) or _hub(path, None)
        if found is None and best:
            raise UserError(f"best=True / --best needs an rl-zoo run folder; {str(path)!r} is not one")
        return found
    if best:
        raise UserError(f"best=True / --best needs an rl-zoo run folder, not the file {str(path)!r}")
    folder = path.parent
    params = folder / path.stem  # <EnvId>.zip beside <EnvId>/config.yml
    if params.is_dir() and ((params / "config.yml").is_file() or (params / "args.yml").is_file()):
        return _zoo_run(folder, path, False)
    if path.name == "best_model.zip":
        found = _zoo_run(folder, path, False)
        if found is not None:
            return found
    return _hub(folder, path)


def says_prev_action(model: str | Path) -> bool:
    """Whether the model was trained seeing the previous executed action (``prev_action: true``), as its robust_rl
    run folder says: ``config.yaml``'s ``hyperparameters.prev_action`` beside the model (or in the run folder of a
    ``checkpoints/step-<n>/model.zip``), or a zoo ``card.json``'s ``hyperparameters.prev_action`` beside it. The
    file must lie in the model's folder (or that run folder); a value other than true/false is a UserError."""
    import json

    model = Path(model)
    root = model.parent
    if root.parent.name == "checkpoints" and not (root / "config.yaml").is_file():
        root = root.parent.parent
    for name in ("config.yaml", "card.json"):
        path = root / name
        if not (path.is_file() or path.is_symlink()):
            continue
        own_file(root, path)
        if name == "config.yaml":
            data = safe_yaml_load(path)
        else:
            try:
                data = json.loads(path.read_text())
            except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError):
                raise UserError(f"{str(path)!r} is not valid JSON; restore the card saved with the model") from None
        hyper = data.get("hyperparameters") if isinstance(data, dict) else None
        value = hyper.get("prev_action", False) if isinstance(hyper, dict) else False
        if value is None:
            value = False
        if not isinstance(value, bool):
            raise UserError(f"prev_action {short(value)} in {str(path)!r} must be true or false (whether the agent "
                            "sees the previous executed action); fix the file")
        return value
    return False
