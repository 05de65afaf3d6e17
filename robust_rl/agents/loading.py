"""``load_agent``: an SB3 ``.zip`` (or ``zoo:<name>``) -> a Victim, with VecNormalize statistics if saved."""

from __future__ import annotations

import json
import pickle
import zipfile
from pathlib import Path

from robust_rl.agents.registry import ALGO_NAMES, algo_class, canonical_algo
from robust_rl.agents.victims import (
    CriticVictim,
    GaussianPolicyVictim,
    NAFVictim,
    ObsNormalizer,
    Victim,
)

VECNORM_NAMES = ("vecnormalize.pkl", "{stem}_vecnormalize.pkl", "{stem}.vecnormalize.pkl", "{stem}.pkl")


def _read_data(path: Path) -> dict:
    try:
        with zipfile.ZipFile(path) as archive:
            names = archive.namelist()
            if "data" not in names or "policy.pth" not in names:
                raise ValueError(f"{str(path)!r} is a zip but not an SB3 model (no 'data'/'policy.pth'); "
                                 "save models with model.save(path)")
            return json.loads(archive.read("data"))
    except zipfile.BadZipFile:
        raise ValueError(f"{str(path)!r} is not a valid SB3 model file (corrupt or not a zip); "
                         "re-save it with model.save(path)") from None
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise ValueError(f"{str(path)!r} has a corrupt 'data' entry; re-save it with model.save(path)") from None


def guess_algo(path: str | Path) -> str:
    """Guess the algorithm of an SB3 ``.zip`` from its stored policy class."""
    data = _read_data(Path(path))
    policy = data.get("policy_class", {})
    module = policy.get("__module__", "") if isinstance(policy, dict) else ""
    if module.startswith("robust_rl.agents.naf"):
        return "ddqn"
    for algo in ("sac", "td3", "ppo", "a2c", "ddpg"):
        if f"stable_baselines3.{algo}." in module:
            return algo
    if module == "stable_baselines3.common.policies":  # ActorCriticPolicy: PPO or A2C
        return "ppo" if "clip_range" in data else "a2c"
    raise ValueError(f"cannot tell which algorithm saved {str(path)!r} (policy module {module!r}); pass "
                     f"--algo / algo= (one of {', '.join(ALGO_NAMES)})")


def find_vecnormalize(path: Path) -> Path | None:
    for pattern in VECNORM_NAMES:
        candidate = path.parent / pattern.format(stem=path.stem)
        if candidate.is_file() and candidate != path:
            return candidate
    return None


def _load_normalizer(path: Path) -> ObsNormalizer | None:
    try:
        with open(path, "rb") as fh:
            vn = pickle.load(fh)
    except Exception as exc:
        raise ValueError(f"cannot read VecNormalize statistics {str(path)!r} ({type(exc).__name__}); "
                         "re-save them with VecNormalize.save(path) or remove the file") from None
    if not hasattr(vn, "obs_rms"):
        raise ValueError(f"{str(path)!r} does not hold VecNormalize statistics; remove or rename it")
    return ObsNormalizer.from_vecnormalize(vn)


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
        raise ValueError(f"model file {text!r} not found; pass a path to an SB3 .zip or zoo:NAME "
                         "(see `robust-rl zoo list`)")
    return path


def load_agent(agent: str | Path, algo: str | None = None, *, surrogate: str | None = None,
               vecnormalize: str | Path | None = None, device: str = "cpu") -> Victim:
    """Load an SB3 model as a Victim.

    agent: path to a ``.zip`` saved by ``model.save`` (or its run folder), or ``"zoo:<name>"``.
    algo: ppo, a2c, sac, td3, ddpg or ddqn (alias naf); guessed from the file when omitted.
    surrogate: the attack objective ("density"/"log_density" for PPO/A2C, "q" for Q-based agents).
    vecnormalize: VecNormalize statistics; by default ``vecnormalize.pkl`` beside the model if present.
    """
    path = resolve_agent_path(agent)
    algo = canonical_algo(algo) if algo else guess_algo(path)
    cls = algo_class(algo)
    _read_data(path)  # clear error for corrupt files before SB3's own messages
    try:
        model = cls.load(path, device=device)
    except (ValueError, KeyError, RuntimeError, AttributeError, TypeError) as exc:
        raise ValueError(f"cannot load {str(path)!r} as {algo} ({type(exc).__name__}: "
                         f"{str(exc).splitlines()[0] if str(exc) else ''}); check --algo") from None
    stats = Path(vecnormalize) if vecnormalize else find_vecnormalize(path)
    normalizer = _load_normalizer(stats) if stats else None
    name = str(agent)[4:] if str(agent).startswith("zoo:") else path.stem if path.stem != "model" \
        else path.parent.name
    if algo in ("ppo", "a2c"):
        victim_cls = GaussianPolicyVictim
    elif algo == "ddqn":
        victim_cls = NAFVictim
    else:
        victim_cls = CriticVictim
    victim = victim_cls(model, algo=algo, normalizer=normalizer, surrogate=surrogate, name=name)
    victim.path = path
    victim.vecnormalize_path = stats
    return victim
