"""``load_agent``: an SB3 ``.zip``, an rl-zoo run folder, a Hub folder (or ``zoo:<name>``) -> a Victim, with the
VecNormalize statistics, env_kwargs and observation wrappers its folder names.

Trust: a local model is unpickled, as SB3's own ``load`` does (its ``data`` entries and the VecNormalize
pickle can run code). Load only files you trust; files from others go through the leaderboard's safe
loader (``robust_rl.security.safe_load``, ``robust-rl leaderboard submit``), which never unpickles.
"""

from __future__ import annotations

import json
import pickle
import zipfile
import zlib
from pathlib import Path

import numpy as np

from robust_rl.agents.folders import AgentFolder, says_prev_action
from robust_rl.agents.registry import ALGO_NAMES, CONTRIB_NAMES, algo_class, canonical_algo
from robust_rl.agents.victims import (
    CriticVictim,
    GaussianPolicyVictim,
    NAFVictim,
    ObsNormalizer,
    QuantileCriticVictim,
    Victim,
)
from robust_rl.agents.zoo_logs import is_zoo_logs, zoo_run_folder
from robust_rl.algos.naf_policy import NAF_POLICY_MODULES
from robust_rl.errors import UserError, short

#: Statistics files looked for beside a plain model zip, in order (``vec_normalize.pkl``: the Hub's spelling).
VECNORM_NAMES = ("vecnormalize.pkl", "vec_normalize.pkl", "{stem}_vecnormalize.pkl", "{stem}_vec_normalize.pkl",
                 "{stem}.vecnormalize.pkl", "{stem}.pkl")


def _read_data(path: Path) -> dict:
    try:
        with zipfile.ZipFile(path) as archive:
            names = archive.namelist()
            if "data" not in names or "policy.pth" not in names:
                raise UserError(f"{str(path)!r} is a zip but not an SB3 model (no 'data'/'policy.pth'); "
                                 "save models with model.save(path)")
            twice = next((name for name in names if names.count(name) > 1), None)
            if twice is not None:  # SB3's load would take the last one; the safe loader refuses it too
                raise UserError(f"{str(path)!r} has the member {short(twice)} twice, so which one loads is up to "
                                "the zip reader; re-save it with model.save(path)")
            data = json.loads(archive.read("data"))
    except (zipfile.BadZipFile, EOFError, OSError, zipfile.LargeZipFile, NotImplementedError, RuntimeError,
            zlib.error):
        raise UserError(f"{str(path)!r} is not a valid SB3 model file (corrupt or not a zip); "
                         "re-save it with model.save(path)") from None
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError):
        raise UserError(f"{str(path)!r} has a corrupt 'data' entry; re-save it with model.save(path)") from None
    if not isinstance(data, dict):
        raise UserError(f"{str(path)!r} has a 'data' entry that is not a JSON object; "
                         "re-save it with model.save(path)")
    return data


def _contrib_algo(name: str) -> str:
    """--algo / algo= of ``load_agent``: the six, plus sb3-contrib's TQC, TRPO and CrossQ."""
    return canonical_algo(name, contrib=True)


def guess_algo(path: str | Path) -> str:
    """Guess the algorithm of an SB3 ``.zip`` from its stored policy class."""
    data = _read_data(Path(path))
    policy = data.get("policy_class", {})
    module = policy.get("__module__", "") if isinstance(policy, dict) else ""
    if module.startswith(NAF_POLICY_MODULES):
        return "ddqn"
    if module.startswith("sb3_contrib."):  # sb3_contrib.<algo>.policies, or .common.recurrent for RecurrentPPO
        part = module.split(".")[1]
        key = "recurrentppo" if part == "common" and "recurrent" in module else part
        return canonical_algo(key, contrib=True)  # a one-line refusal for those that cannot be attacked
    for algo in ("sac", "td3", "ppo", "a2c", "ddpg"):
        if f"stable_baselines3.{algo}." in module:
            return algo
    if module == "stable_baselines3.common.policies":  # ActorCriticPolicy: PPO, A2C or sb3-contrib's TRPO
        return "trpo" if "cg_max_steps" in data else "ppo" if "clip_range" in data else "a2c"
    raise UserError(f"cannot tell which algorithm saved {str(path)!r} (policy module {module!r}); pass "
                     f"--algo / algo= (one of {', '.join([*ALGO_NAMES, *CONTRIB_NAMES])})")


def find_vecnormalize(path: Path) -> Path | None:
    """The statistics beside the model ``path`` (``VECNORM_NAMES``, first found), or None. Two different files
    under the two spellings (``vecnormalize.pkl``, ``vec_normalize.pkl``) are an error: which is right is not ours
    to guess."""
    found = [c for c in (path.parent / pattern.format(stem=path.stem) for pattern in VECNORM_NAMES)
             if c.is_file() and c != path]
    spellings = [c for c in found if c.name in VECNORM_NAMES[:2]]
    if len(spellings) == 2 and spellings[0].read_bytes() != spellings[1].read_bytes():
        raise UserError(f"{short(str(spellings[0]))} and {short(spellings[1].name)} beside the model differ; keep the "
                        "one saved with this model (or pass --vecnormalize FILE)")
    return found[0] if found else None


def _load_normalizer(path: Path, obs_shape: tuple, frame_stack: int = 0) -> ObsNormalizer | None:
    """VecNormalize statistics from ``path`` (a pickle, as SB3 saves them), checked against the model's
    observation shape (before frame stacking when the folder stacks frames)."""
    try:
        with open(path, "rb") as fh:
            vn = pickle.load(fh)
    except FileNotFoundError:
        raise UserError(f"VecNormalize statistics {str(path)!r} not found; pass the file that was saved with "
                         "the model") from None
    except Exception as exc:
        raise UserError(f"cannot read VecNormalize statistics {str(path)!r} ({type(exc).__name__}); "
                         "re-save them with VecNormalize.save(path) or remove the file") from None
    if not hasattr(vn, "obs_rms"):
        raise UserError(f"{str(path)!r} does not hold VecNormalize statistics; remove or rename it")
    try:
        if not getattr(vn, "norm_obs", True):
            return None
        mean = np.asarray(vn.obs_rms.mean, dtype=np.float64)
        var = np.asarray(vn.obs_rms.var, dtype=np.float64)
        clip, eps = float(vn.clip_obs), float(vn.epsilon)
        bad = not (np.isfinite(mean).all() and np.isfinite(var).all() and (var >= 0).all() and clip > 0
                   and np.isfinite(clip) and eps >= 0 and np.isfinite(eps))
    except Exception as exc:
        raise UserError(f"VecNormalize statistics {str(path)!r} are malformed ({type(exc).__name__}); "
                         "re-save them with VecNormalize.save(path)") from None
    if bad:
        raise UserError(f"VecNormalize statistics {str(path)!r} hold NaN/inf or negative variances; "
                         "re-save them with VecNormalize.save(path)")
    expect = tuple(obs_shape)
    if frame_stack:
        expect = (*expect[:-1], expect[-1] // frame_stack) if expect and expect[-1] % frame_stack == 0 else None
    if mean.shape != expect or var.shape != expect:
        raise UserError(f"VecNormalize statistics {str(path)!r} have shape {mean.shape} but the model's "
                         f"observations are {expect}; use the statistics saved with this model")
    normalizer = ObsNormalizer.from_vecnormalize(vn)
    return normalizer.tiled(frame_stack) if frame_stack else normalizer


def resolve_agent_path(agent: str | Path) -> Path:
    text = str(agent)
    if text.startswith("zoo:"):
        from robust_rl.agents.zoo import checked_zoo_model_path

        return checked_zoo_model_path(text[4:])  # every file against its card's sha256
    path = Path(text)
    if path.is_dir() and (path / "model.zip").is_file():
        path = path / "model.zip"
    if not path.is_file() and path.with_suffix(".zip").is_file():
        path = path.with_suffix(".zip")
    if not path.is_file():
        raise UserError(f"model file {text!r} not found; pass a path to an SB3 .zip, an rl-zoo run folder, a Hub "
                         "folder or zoo:NAME (see `robust-rl zoo list`)")
    return path


def _check_named(flag: str, given: str | None, named: str | None, folder: AgentFolder, canon=str) -> str | None:
    if given is None or named is None:
        return named if given is None else given
    if canon(given) != canon(named):
        raise UserError(f"{flag} {given} disagrees with the agent folder, which names {named} "
                         f"({str(folder.config or folder.model)!r}); drop {flag} or pass the matching agent")
    return canon(named)


def _load_model(cls, path: Path, algo: str, device: str):
    import warnings

    _read_data(path)  # clear error for corrupt files before SB3's own messages
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # SB3 warns, then fails, on entries it cannot deserialise
            return cls.load(path, device=device)
    except (MemoryError, RecursionError) as exc:
        raise UserError(f"cannot load {str(path)!r} as {algo} ({type(exc).__name__}); the file is malformed") \
            from None
    except Exception as exc:  # a malformed model must never end in a traceback: one line, exit 2
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        raise UserError(f"cannot load {str(path)!r} as {algo} ({type(exc).__name__}"
                         f"{': ' + first[:200] if first else ''}); check --algo, or re-save it with model.save(path)") \
            from None


def _stats_warning(model, path: Path, env_id: str | None, folder: AgentFolder | None) -> str | None:
    """The loud warning for a model that looks trained on normalised observations and has no statistics (None
    when it does not, or when that cannot be told); also raised as a ``NormalisationWarning``."""
    import warnings

    from robust_rl.agents.norm_check import JUMP_THRESHOLD, NormalisationWarning, normalisation_evidence

    env_kwargs = dict(folder.env_kwargs) if folder is not None else None
    evidence = normalisation_evidence(model, env_id, env_kwargs)
    if not evidence["normalised"]:
        return None
    if evidence["signal"] == "training state":
        why = "its saved training state was recorded under VecNormalize"
    else:
        why = (f"the last observation saved with it is {evidence['jump']:.1f} typical env steps from its raw twin, "
               f"more than the one step ({JUMP_THRESHOLD:g}) there is without VecNormalize")
    message = (f"{short(str(path))} looks trained on normalised observations ({why}), but no VecNormalize statistics "
               "were found, so it sees raw observations and its returns will be wrong. Fix: put the statistics saved "
               "with it beside it as vecnormalize.pkl (or vec_normalize.pkl), or pass --vecnormalize FILE "
               "(load_agent(..., vecnormalize=FILE))")
    warnings.warn(message, NormalisationWarning, stacklevel=3)
    return message


def load_agent(agent: str | Path, algo: str | None = None, *, env_id: str | None = None, best: bool = False,
               surrogate: str | None = None, vecnormalize: str | Path | None = None, device: str = "cpu",
               exp_id: int | None = None) -> Victim:
    """Load an SB3 model as a Victim. Loading unpickles (as SB3's ``load`` does): only load files you trust;
    for files from others use ``robust_rl.security.safe_load`` (``robust-rl leaderboard submit``).

    agent: a ``.zip`` saved by ``model.save`` (or robust_rl's run folder), an rl-zoo run folder
      (``logs/<algo>/<EnvId>_<N>/``), a Hub download folder (``<algo>-<EnvId>.zip`` with config.yml,
      env_kwargs.yml, vec_normalize.pkl beside it), a zip inside either, or ``"zoo:<name>"``.
    algo: ppo, a2c, sac, td3, ddpg or ddqn (alias naf), or sb3-contrib's tqc, trpo, crossq (RecurrentPPO and
      other policies this interface cannot attack are refused, one line saying why); read from the folder or
      guessed from the file when omitted; ValueError if it disagrees with the folder. env_id: likewise
      (``victim.env_id`` holds the folder's). best: an rl-zoo run folder's ``best_model.zip`` instead of
      ``<EnvId>.zip``. An rl-zoo logs root (``logs/``, rl_zoo3's ``-f``; or ``logs/<algo>/``) with ``algo`` and
      ``env_id`` picks the run ``logs/<algo>/<env_id>_<exp_id>/`` (``exp_id`` None or 0: the latest, as rl_zoo3's
      ``enjoy`` does; ``zoo_logs.zoo_run_folder``).
    surrogate: the attack objective ("density"/"log_density" for PPO/A2C, "q" for Q-based agents).
    vecnormalize: VecNormalize statistics; by default the folder's (rl-zoo ``<EnvId>/vecnormalize.pkl``, Hub
      ``vec_normalize.pkl``; ValueError naming the file when the folder says it normalised and the file is
      missing) or ``vecnormalize.pkl`` / ``vec_normalize.pkl`` beside a plain model (``VECNORM_NAMES``).
      ``victim.vecnormalize_path`` is the file applied (None: none); a plain model that looks trained on
      normalised observations and has none gets ``victim.stats_warning`` (also a ``NormalisationWarning``;
      ``robust_rl.agents.norm_check``).
    A memory agent (its robust_rl run folder's ``config.yaml`` or its zoo card says ``prev_action: true``;
    ``folders.says_prev_action``) gets ``PrevActionPipeline`` as its ``obs_pipeline``, so every env it is
    evaluated or attacked on appends the previous executed action.
    """
    from robust_rl.agents.folders import inspect_agent
    from robust_rl.agents.obs_pipeline import ObsPipeline

    text = str(agent)
    folder = None
    if exp_id is not None and (text.startswith("zoo:") or not Path(text).is_dir()):
        raise UserError(f"--exp-id / exp_id picks a run in an rl-zoo logs folder; {short(text)} is not a folder "
                        "(pass the logs folder rl_zoo3 trained into, with --algo and --env)")
    if exp_id is not None or is_zoo_logs(text, algo):
        text = str(zoo_run_folder(text, algo, env_id, exp_id or 0))
        agent = text
    if not text.startswith("zoo:") and Path(text).exists():
        folder = inspect_agent(text, best=best)
    elif best:
        raise UserError(f"best=True / --best needs an rl-zoo run folder; {text!r} is not one")
    path = folder.model if folder is not None else resolve_agent_path(agent)
    if folder is not None:
        algo = _check_named("--algo", algo, folder.algo, folder, _contrib_algo)
        env_id = _check_named("--env", env_id, folder.env_id, folder)
    algo = _contrib_algo(algo) if algo else guess_algo(path)
    model = _load_model(algo_class(algo), path, algo, device)
    time_feature, frame_stack = (folder.time_feature(), folder.frame_stack) if folder is not None else (None, 0)
    if vecnormalize:
        stats = Path(vecnormalize)
    elif folder is not None:
        stats = folder.stats if folder.needs_stats else None
        if stats is not None and not stats.is_file():
            raise UserError(f"the agent was trained with normalisation ({str(folder.config)!r}: normalize) but its "
                             f"statistics {str(stats)!r} are missing; put the file saved with the model there")
    else:
        stats = find_vecnormalize(path)
    obs_shape = tuple(model.observation_space.shape or ())
    normalizer = _load_normalizer(stats, obs_shape, frame_stack) if stats else None
    name = text[4:] if text.startswith("zoo:") else path.stem if path.stem not in ("model", "best_model") \
        else path.parent.name
    if algo in ("ppo", "a2c", "trpo"):
        victim_cls = GaussianPolicyVictim
    elif algo == "ddqn":
        victim_cls = NAFVictim
    elif algo == "tqc":
        victim_cls = QuantileCriticVictim
    else:
        victim_cls = CriticVictim
    try:
        victim = victim_cls(model, algo=algo, normalizer=normalizer, surrogate=surrogate, name=name)
    except (AttributeError, TypeError, RuntimeError, KeyError, IndexError) as exc:
        raise UserError(f"{str(path)!r} loaded but is not a usable {algo} policy ({type(exc).__name__}); "
                         "check --algo") from None
    victim.path = path
    victim.vecnormalize_path = stats
    said = folder is not None and folder.config is not None and folder.config.is_file()  # its config.yml said
    victim.stats_warning = None if normalizer is not None or stats is not None or text.startswith("zoo:") or said \
        else _stats_warning(model, path, env_id, folder)
    if folder is not None:
        victim.env_id = env_id
        victim.env_kwargs = dict(folder.env_kwargs)
        pad = None if normalizer is None or not frame_stack else normalizer.mean[: obs_shape[-1] // frame_stack]
        pipeline = ObsPipeline(time_feature=time_feature, frame_stack=frame_stack, pad=pad)
        victim.obs_pipeline = pipeline if pipeline.active else None
        victim.folder = folder
    if says_prev_action(path):  # a memory agent: its envs append the previous executed action
        from robust_rl.envs.prev_action import PrevActionPipeline

        victim.obs_pipeline = PrevActionPipeline(victim.obs_pipeline)
    return victim
