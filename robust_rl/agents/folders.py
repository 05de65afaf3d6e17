"""Agent folders as they lie on disk: rl-baselines3-zoo run folders and Hub downloads.

rl-zoo run folder (``logs/<algo>/<EnvId>_<N>/``)::

    <EnvId>.zip   best_model.zip (optional)
    <EnvId>/args.yml  <EnvId>/config.yml  <EnvId>/vecnormalize.pkl (when trained with normalize)

Hub download (``<algo>-<EnvId>/`` as ``rl_zoo3.push_to_hub`` lays it out)::

    <algo>-<EnvId>.zip  config.yml  args.yml  env_kwargs.yml  vec_normalize.pkl (when normalised)

rl_zoo3 writes its YAML with ``yaml.dump`` of an ``OrderedDict``, i.e. with the
``!!python/object/apply:collections.OrderedDict`` tag; ``safe_yaml_load`` understands that tag and nothing
else (it never constructs arbitrary Python objects). ``inspect_agent`` reads what the folder says (algo, env
id, env_kwargs, normalisation, wrappers, frame stacking) as rl_zoo3's ``enjoy.py`` and ``create_test_env``
use it, and names the files it expects.
"""

from __future__ import annotations

import ast
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from robust_rl.agents.registry import ALGO_NAMES

ORDERED_DICT_TAG = "tag:yaml.org,2002:python/object/apply:collections.OrderedDict"
# Wrappers the evaluation reproduces (by the names rl-zoo configs use for them).
TIME_FEATURE_NAMES = ("sb3_contrib.common.wrappers.TimeFeatureWrapper",
                      "sb3_contrib.common.wrappers.time_feature.TimeFeatureWrapper",
                      "rl_zoo3.wrappers.TimeFeatureWrapper", "utils.wrappers.TimeFeatureWrapper")
# Config keys that change what the policy sees at test time; anything not listed here is training-only.
_UNSUPPORTED_KEYS = ("vec_env_wrapper",)


class _ZooLoader(yaml.SafeLoader):
    """SafeLoader plus rl_zoo3's OrderedDict tag (read as a plain dict, order kept)."""


def _ordered_dict(loader: _ZooLoader, node: yaml.Node) -> dict:
    args = loader.construct_sequence(node, deep=True)  # [[ [key, value], ... ]]
    pairs = args[0] if args else []
    if not isinstance(pairs, list) or not all(isinstance(p, list) and len(p) == 2 for p in pairs):
        raise yaml.constructor.ConstructorError(None, None, "OrderedDict tag without a list of [key, value] pairs",
                                                node.start_mark)
    return {k: v for k, v in pairs}


_ZooLoader.add_constructor(ORDERED_DICT_TAG, _ordered_dict)


def safe_yaml_load(path: str | Path) -> Any:
    """Parse an rl_zoo3 YAML file: safe YAML plus the OrderedDict tag, nothing more (ValueError otherwise)."""
    path = Path(path)
    try:
        return yaml.load(path.read_text(encoding="utf-8"), Loader=_ZooLoader)  # noqa: S506 (safe subclass)
    except yaml.YAMLError as exc:
        what = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ValueError(f"cannot read {str(path)!r} ({what}); only plain YAML and rl_zoo3's "
                         "OrderedDict tag are read") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"cannot read {str(path)!r} ({type(exc).__name__})") from None


def _literal_kwargs(text: str, what: str, path: Path) -> dict:
    """``"{'norm_obs': True}"`` or ``"dict(norm_obs=True)"`` -> dict, without eval."""
    try:
        tree = ast.parse(text.strip(), mode="eval").body
        if isinstance(tree, ast.Call) and isinstance(tree.func, ast.Name) and tree.func.id == "dict" \
                and not tree.args:
            return {kw.arg: ast.literal_eval(kw.value) for kw in tree.keywords}
        value = ast.literal_eval(tree)
    except (SyntaxError, ValueError, TypeError):
        value = None
    if not isinstance(value, dict):
        raise ValueError(f"{what} {text!r} in {str(path)!r} is not a literal dict; write it as "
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
        raise ValueError(f"normalize: {value!r} in {str(path)!r}; expected true/false or a dict of VecNormalize "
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
            raise ValueError(f"env_wrapper entry {item!r} in {str(path)!r} is neither a wrapper name nor "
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
                    raise ValueError(f"TimeFeatureWrapper options {sorted(unknown)} in {str(self.config)!r} are "
                                     "not supported (max_steps, test_mode are)")
                found = dict(kwargs)
            else:
                raise ValueError(f"{str(self.config)!r} names env wrapper {name!r}, which the evaluation does not "
                                 f"reproduce (supported: sb3_contrib's TimeFeatureWrapper, frame_stack); evaluating "
                                 "without it would give a wrong number")
        if found is not None and len(self.wrappers) > 1:
            raise ValueError(f"{str(self.config)!r} names several env wrappers; only TimeFeatureWrapper alone is "
                             "supported")
        return found


def _env_from_run_name(name: str) -> str | None:
    """``Hopper-v5_1`` -> ``Hopper-v5`` (rl-zoo appends ``_<N>``)."""
    head, sep, tail = name.rpartition("_")
    return head if sep and tail.isdigit() and head else None


def _read_config(config: Path | None, args: Path | None, env_kwargs_file: Path | None) -> dict[str, Any]:
    hyper = safe_yaml_load(config) if config is not None and config.is_file() else {}
    if not isinstance(hyper, dict):
        raise ValueError(f"{str(config)!r} does not hold a mapping of hyperparameters; is it rl-zoo's config.yml?")
    saved = safe_yaml_load(args) if args is not None and args.is_file() else {}
    if not isinstance(saved, dict):
        raise ValueError(f"{str(args)!r} does not hold a mapping of arguments; is it rl-zoo's args.yml?")
    env_kwargs = hyper.get("env_kwargs") or {}
    if saved.get("env_kwargs") is not None:  # enjoy.py: args.yml's env_kwargs win
        env_kwargs = saved["env_kwargs"]
    if env_kwargs_file is not None and env_kwargs_file.is_file():
        from_file = safe_yaml_load(env_kwargs_file)
        if from_file:
            env_kwargs = from_file
    if not isinstance(env_kwargs, dict):
        raise ValueError(f"env_kwargs {env_kwargs!r} in the folder of {str(config or args)!r} is not a mapping")
    where = config if config is not None and config.is_file() else args
    for key in _UNSUPPORTED_KEYS:
        if hyper.get(key):
            raise ValueError(f"{str(where)!r} names {key} {hyper[key]!r}, which the evaluation does not reproduce; "
                             "evaluating without it would give a wrong number")
    frame_stack = hyper.get("frame_stack") or 0
    if isinstance(frame_stack, bool) or not isinstance(frame_stack, int) or frame_stack < 0:
        raise ValueError(f"frame_stack {frame_stack!r} in {str(where)!r} must be an integer >= 0")
    return {"algo": saved.get("algo"), "env_id": saved.get("env"), "env_kwargs": dict(env_kwargs),
            "normalize": normalize_kwargs(hyper.get("normalize"), where) if where is not None else None,
            "wrappers": parse_wrappers(hyper.get("env_wrapper"), where), "frame_stack": frame_stack,
            "config": where}


def _stats_without_config(cfg: dict, config: Path, stats: Path) -> None:
    """No config.yml to say whether it normalised, but statistics lie there: use them (never drop them)."""
    if not config.is_file() and cfg["normalize"] is None and stats.is_file():
        cfg["normalize"] = {"norm_obs": True, "norm_reward": False}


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
            raise ValueError(f"rl-zoo run folder {str(folder)!r} has no {model.name}"
                             + ("" if best else "; pass best=True / --best for best_model.zip"))
    cfg = _read_config(params / "config.yml", params / "args.yml", params / "env_kwargs.yml")
    _stats_without_config(cfg, params / "config.yml", params / "vecnormalize.pkl")
    algo = cfg["algo"] or (folder.parent.name if folder.parent.name in ALGO_NAMES else None)
    return AgentFolder(kind="rl-zoo", model=model, algo=algo, env_id=cfg["env_id"] or params.name,
                       env_kwargs=cfg["env_kwargs"], normalize=cfg["normalize"], stats=params / "vecnormalize.pkl",
                       wrappers=cfg["wrappers"], frame_stack=cfg["frame_stack"], config=cfg["config"])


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
            raise ValueError(f"Hub folder {str(folder)!r} should hold one <algo>-<EnvId>.zip (found {found}); "
                             "pass the model file itself")
        model = zips[0]
    cfg = _read_config(folder / "config.yml", folder / "args.yml", folder / "env_kwargs.yml")
    _stats_without_config(cfg, folder / "config.yml", folder / "vec_normalize.pkl")
    algo, env = _hub_name(model.stem)
    return AgentFolder(kind="hub", model=model, algo=cfg["algo"] or algo, env_id=cfg["env_id"] or env,
                       env_kwargs=cfg["env_kwargs"], normalize=cfg["normalize"], stats=folder / "vec_normalize.pkl",
                       wrappers=cfg["wrappers"], frame_stack=cfg["frame_stack"], config=cfg["config"])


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
            raise ValueError(f"best=True / --best needs an rl-zoo run folder; {str(path)!r} is not one")
        return found
    if best:
        raise ValueError(f"best=True / --best needs an rl-zoo run folder, not the file {str(path)!r}")
    folder = path.parent
    params = folder / path.stem  # <EnvId>.zip beside <EnvId>/config.yml
    if params.is_dir() and ((params / "config.yml").is_file() or (params / "args.yml").is_file()):
        return _zoo_run(folder, path, False)
    if path.name == "best_model.zip":
        found = _zoo_run(folder, path, False)
        if found is not None:
            return found
    return _hub(folder, path)
