"""Model cards for zoo agents: evaluate a finished run folder and publish it into the zoo; check a reproduction.

``robust-rl zoo add RUN_DIR --name ppo-LunarLanderContinuous-v3`` copies ``model.zip`` (and
``vecnormalize.pkl``) into ``robust_rl/agents/zoo/<name>/`` and writes ``card.json``: recipe, seed,
timesteps, wall time, the command that reproduces it, the nominal return over 100 fixed-seed episodes
(deterministic actions), and sha256 sums. Cards are the source of the README's zoo table.
``robust-rl zoo check RUN_DIR --name NAME`` compares a run with a published agent (``check_run``).

Making a card evaluates the agent, so this job sits above both ``agents`` and ``eval``.
"""

from __future__ import annotations

import json
import pickle
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from robust_rl._portable import portable_command
from robust_rl.agents import load_agent
from robust_rl.agents.registry import algo_class
from robust_rl.agents.zoo import ZOO_DIR, zoo_model_path
from robust_rl.errors import UserError
from robust_rl.eval import evaluate
from robust_rl.io import atomic_dir, sha256_file
from robust_rl.platform_info import platform_record
from robust_rl.stats import bootstrap_ci

__all__ = ["add_to_zoo", "check_run", "make_card"]


def _versions() -> dict[str, str]:
    import gymnasium
    import stable_baselines3
    import torch

    import robust_rl

    return {"robust_rl": robust_rl.__version__, "stable_baselines3": stable_baselines3.__version__,
            "gymnasium": gymnasium.__version__, "torch": torch.__version__}


def _run_file(path: Path, parse, error) -> dict:
    """A run folder's config.yaml / done.json as a mapping ({} when absent); a corrupt one is a ``UserError``."""
    if not path.is_file():
        return {}
    try:
        data = parse(path.read_text())
    except (error, UnicodeDecodeError) as exc:
        raise UserError(f"{str(path)!r} cannot be read ({str(exc).splitlines()[0][:120]}); pass a run folder "
                        "written by robust-rl train, or restore the file") from None
    if not isinstance(data, dict):
        raise UserError(f"{str(path)!r} is not a mapping; pass a run folder written by robust-rl train")
    return data


def make_card(run_dir: str | Path, name: str, *, episodes: int = 100, seed: int = 0, target: float | None = None,
              notes: str = "", progress: bool = False) -> dict[str, Any]:
    """Evaluate the run's final model and return its card (does not copy anything)."""
    run = Path(run_dir)
    model = run / "model.zip"
    if not model.is_file():
        raise UserError(f"{str(run)!r} has no model.zip; pass a finished run folder (robust-rl train ... --out)")
    config = _run_file(run / "config.yaml", yaml.safe_load, yaml.YAMLError)
    done = _run_file(run / "done.json", json.loads, json.JSONDecodeError)
    env_id = config.get("env_id")
    if not env_id:
        raise UserError(f"{str(run)!r} has no config.yaml naming its env; it was not made by robust-rl train")
    victim = load_agent(model, config.get("algo"))
    t0 = time.time()
    result = evaluate(victim, env_id, None, episodes=episodes, seed=seed, progress=progress)
    s = result.summary()
    card = {
        "name": name, "algo": config.get("algo"), "env_id": env_id, "seed": config.get("seed"),
        "timesteps": done.get("num_timesteps", config.get("n_timesteps")), "wall_s": done.get("wall_s"),
        "cpu_s": done.get("cpu_s"),
        "recipe_file": config.get("recipe_file"), "hyperparameters": config.get("hyperparameters"),
        "init_from": config.get("init_from"),
        "command": portable_command((run / "command.txt").read_text().strip())
        if (run / "command.txt").is_file() else None,
        "mean_return": round(s["mean"], 2), "std_return": round(s["std"], 2), "median_return": round(s["median"], 2),
        "min_return": round(s["min"], 2), "max_return": round(s["max"], 2), "mean_length": round(s["mean_length"], 1),
        "episodes": episodes, "eval_seed": seed, "deterministic": True, "target": target,
        "meets_target": None if target is None else bool(s["mean"] >= target),
        "eval_wall_s": round(time.time() - t0, 1), "notes": notes,
        "returns": [round(float(r), 3) for r in result.returns],
        "sha256": {"model.zip": sha256_file(model)},
        "versions": _versions(), "platform": platform_record(), "code": __import__("robust_rl").code_version(),
        "created": time.strftime("%Y-%m-%d"),
    }
    if (run / "vecnormalize.pkl").is_file():
        card["sha256"]["vecnormalize.pkl"] = sha256_file(run / "vecnormalize.pkl")
    return card


def add_to_zoo(run_dir: str | Path, name: str, *, episodes: int = 100, seed: int = 0, target: float | None = None,
               notes: str = "", zoo_dir: str | Path | None = None, progress: bool = False) -> Path:
    """Evaluate ``run_dir`` and publish it as ``zoo:<name>``. Returns the agent's zoo folder."""
    card = make_card(run_dir, name, episodes=episodes, seed=seed, target=target, notes=notes, progress=progress)
    dest = Path(zoo_dir or ZOO_DIR) / name
    with atomic_dir(dest, mkdir=True) as tmp:
        shutil.copy2(Path(run_dir) / "model.zip", tmp / "model.zip")
        if (Path(run_dir) / "vecnormalize.pkl").is_file():
            shutil.copy2(Path(run_dir) / "vecnormalize.pkl", tmp / "vecnormalize.pkl")
        (tmp / "card.json").write_text(json.dumps(card, indent=1) + "\n")
    return dest


def _policy_tensors(model_path: Path, algo: str | None) -> dict[str, Any]:
    model = algo_class(algo or "ppo").load(model_path, device="cpu")
    return {k: v.detach().cpu().numpy() for k, v in model.policy.state_dict().items()}


def _vecnorm_stats(path: Path) -> dict[str, Any] | None:
    if not path.is_file():
        return None
    with open(path, "rb") as fh:
        vn = pickle.load(fh)
    return {"obs_mean": vn.obs_rms.mean, "obs_var": vn.obs_rms.var, "ret_var": vn.ret_rms.var}


def check_run(run_dir: str | Path, name: str, *, episodes: int | None = None, zoo_dir: str | Path | None = None,
              progress: bool = False) -> dict[str, Any]:
    """Compare a run folder (e.g. a reproduction made with the card's ``command``) with ``zoo:<name>``.

    Reports whether the policy weights and VecNormalize statistics are bit-identical (and the largest
    absolute difference where not), re-evaluates the run on the card's episode seeds, and compares the
    returns episode by episode (paired: same seeds) with a seeded bootstrap 95% interval of the mean
    difference. ``verdict``: ``"bit-identical"`` (same weights), ``"within noise"`` (the interval holds 0),
    or ``"different"``.
    """
    run = Path(run_dir)
    if not (run / "model.zip").is_file():
        raise UserError(f"{str(run)!r} has no model.zip; pass a finished run folder (robust-rl train ... --out)")
    if zoo_dir is None:
        ref_dir = zoo_model_path(name).parent
    else:
        ref_dir = Path(zoo_dir) / name
        if not (ref_dir / "model.zip").is_file():
            raise UserError(f"no zoo agent named {name!r} in {str(zoo_dir)!r}")
    card = json.loads((ref_dir / "card.json").read_text())
    algo = card.get("algo")
    mine, ref = _policy_tensors(run / "model.zip", algo), _policy_tensors(ref_dir / "model.zip", algo)
    if set(mine) != set(ref) or any(mine[k].shape != ref[k].shape for k in ref):
        raise UserError(f"{str(run)!r} and zoo:{name} have different network architectures; "
                         f"compare a run made from the card's recipe")
    max_diff = max(float(np.max(np.abs(mine[k] - ref[k]), initial=0.0)) for k in ref)
    weights_identical = all(np.array_equal(mine[k], ref[k]) for k in ref)
    vn_mine, vn_ref = _vecnorm_stats(run / "vecnormalize.pkl"), _vecnorm_stats(ref_dir / "vecnormalize.pkl")
    if (vn_mine is None) != (vn_ref is None):
        raise UserError(f"one of {str(run)!r} and zoo:{name} normalises observations and the other does not")
    vn_identical = None if vn_mine is None else all(np.array_equal(vn_mine[k], vn_ref[k]) for k in vn_ref)
    vn_diff = 0.0 if vn_mine is None else max(float(np.max(np.abs(vn_mine[k] - vn_ref[k]))) for k in vn_ref)

    ref_returns = np.asarray(card.get("returns", []), dtype=float)
    n = int(episodes or len(ref_returns) or card.get("episodes", 100))
    if n > len(ref_returns):
        raise UserError(f"zoo:{name}'s card holds {len(ref_returns)} episode returns; pass --episodes "
                         f"{len(ref_returns)} or fewer")
    victim = load_agent(run / "model.zip", algo)
    result = evaluate(victim, card["env_id"], None, episodes=n, seed=int(card.get("eval_seed", 0)), progress=progress)
    returns = np.asarray(result.returns, dtype=float)
    diff = returns - ref_returns[:n]
    low, high = bootstrap_ci(diff, np.mean, seed=0) if n > 1 else (float(diff[0]), float(diff[0]))
    if weights_identical and vn_identical is not False:
        verdict = "bit-identical"
    elif low <= 0.0 <= high:
        verdict = "within noise"
    else:
        verdict = "different"
    return {
        "run": str(run), "zoo": name, "weights_identical": weights_identical, "max_abs_weight_diff": max_diff,
        "vecnormalize_identical": vn_identical, "max_abs_vecnormalize_diff": vn_diff, "episodes": n,
        "mean_return": float(returns.mean()), "zoo_mean_return": float(ref_returns[:n].mean()),
        "mean_difference": float(diff.mean()), "difference_ci95": [float(low), float(high)],
        "returns_identical": bool(np.array_equal(np.round(returns, 3), ref_returns[:n])), "verdict": verdict,
    }
