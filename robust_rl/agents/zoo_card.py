"""Model cards for zoo agents: evaluate a finished run folder and publish it into the zoo.

``robust-rl zoo add RUN_DIR --name ppo-LunarLanderContinuous-v3`` copies ``model.zip`` (and
``vecnormalize.pkl``) into ``robust_rl/agents/zoo/<name>/`` and writes ``card.json``: recipe, seed,
timesteps, wall time, the command that reproduces it, the nominal return over 100 fixed-seed episodes
(deterministic actions), and sha256 sums. Cards are the source of the README's zoo table.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
from pathlib import Path
from typing import Any

import yaml

from robust_rl._portable import portable_command
from robust_rl.platform_info import platform_record


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _versions() -> dict[str, str]:
    import gymnasium
    import stable_baselines3
    import torch

    import robust_rl

    return {"robust_rl": robust_rl.__version__, "stable_baselines3": stable_baselines3.__version__,
            "gymnasium": gymnasium.__version__, "torch": torch.__version__}


def make_card(run_dir: str | Path, name: str, *, episodes: int = 100, seed: int = 0, target: float | None = None,
              notes: str = "", progress: bool = False) -> dict[str, Any]:
    """Evaluate the run's final model and return its card (does not copy anything)."""
    from robust_rl.agents import load_agent
    from robust_rl.eval import evaluate

    run = Path(run_dir)
    model = run / "model.zip"
    if not model.is_file():
        raise ValueError(f"{str(run)!r} has no model.zip; pass a finished run folder (robust-rl train ... --out)")
    config = yaml.safe_load((run / "config.yaml").read_text()) if (run / "config.yaml").is_file() else {}
    done = json.loads((run / "done.json").read_text()) if (run / "done.json").is_file() else {}
    env_id = config.get("env_id")
    if not env_id:
        raise ValueError(f"{str(run)!r} has no config.yaml naming its env; it was not made by robust-rl train")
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
        "sha256": {"model.zip": sha256(model)},
        "versions": _versions(), "platform": platform_record(), "code": __import__("robust_rl").code_version(),
        "created": time.strftime("%Y-%m-%d"),
    }
    if (run / "vecnormalize.pkl").is_file():
        card["sha256"]["vecnormalize.pkl"] = sha256(run / "vecnormalize.pkl")
    return card


def add_to_zoo(run_dir: str | Path, name: str, *, episodes: int = 100, seed: int = 0, target: float | None = None,
               notes: str = "", zoo_dir: str | Path | None = None, progress: bool = False) -> Path:
    """Evaluate ``run_dir`` and publish it as ``zoo:<name>``. Returns the agent's zoo folder."""
    from robust_rl.agents.zoo import ZOO_DIR

    card = make_card(run_dir, name, episodes=episodes, seed=seed, target=target, notes=notes, progress=progress)
    dest = Path(zoo_dir or ZOO_DIR) / name
    tmp = dest.with_name(f".{name}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    shutil.copy2(Path(run_dir) / "model.zip", tmp / "model.zip")
    if (Path(run_dir) / "vecnormalize.pkl").is_file():
        shutil.copy2(Path(run_dir) / "vecnormalize.pkl", tmp / "vecnormalize.pkl")
    (tmp / "card.json").write_text(json.dumps(card, indent=1) + "\n")
    shutil.rmtree(dest, ignore_errors=True)
    os.replace(tmp, dest)
    return dest


def _policy_tensors(model_path: Path, algo: str | None) -> dict[str, Any]:
    from robust_rl.agents.registry import algo_class

    model = algo_class(algo or "ppo").load(model_path, device="cpu")
    return {k: v.detach().cpu().numpy() for k, v in model.policy.state_dict().items()}


def _vecnorm_stats(path: Path) -> dict[str, Any] | None:
    if not path.is_file():
        return None
    import pickle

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
    import numpy as np

    from robust_rl.agents import load_agent
    from robust_rl.eval import evaluate
    from robust_rl.eval.stats import bootstrap_ci

    run = Path(run_dir)
    if not (run / "model.zip").is_file():
        raise ValueError(f"{str(run)!r} has no model.zip; pass a finished run folder (robust-rl train ... --out)")
    if zoo_dir is None:
        from robust_rl.agents.zoo import zoo_model_path

        ref_dir = zoo_model_path(name).parent
    else:
        ref_dir = Path(zoo_dir) / name
        if not (ref_dir / "model.zip").is_file():
            raise ValueError(f"no zoo agent named {name!r} in {str(zoo_dir)!r}")
    card = json.loads((ref_dir / "card.json").read_text())
    algo = card.get("algo")
    mine, ref = _policy_tensors(run / "model.zip", algo), _policy_tensors(ref_dir / "model.zip", algo)
    if set(mine) != set(ref) or any(mine[k].shape != ref[k].shape for k in ref):
        raise ValueError(f"{str(run)!r} and zoo:{name} have different network architectures; "
                         f"compare a run made from the card's recipe")
    max_diff = max(float(np.max(np.abs(mine[k] - ref[k]), initial=0.0)) for k in ref)
    weights_identical = all(np.array_equal(mine[k], ref[k]) for k in ref)
    vn_mine, vn_ref = _vecnorm_stats(run / "vecnormalize.pkl"), _vecnorm_stats(ref_dir / "vecnormalize.pkl")
    if (vn_mine is None) != (vn_ref is None):
        raise ValueError(f"one of {str(run)!r} and zoo:{name} normalises observations and the other does not")
    vn_identical = None if vn_mine is None else all(np.array_equal(vn_mine[k], vn_ref[k]) for k in vn_ref)
    vn_diff = 0.0 if vn_mine is None else max(float(np.max(np.abs(vn_mine[k] - vn_ref[k]))) for k in vn_ref)

    ref_returns = np.asarray(card.get("returns", []), dtype=float)
    n = int(episodes or len(ref_returns) or card.get("episodes", 100))
    if n > len(ref_returns):
        raise ValueError(f"zoo:{name}'s card holds {len(ref_returns)} episode returns; pass --episodes "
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


#: Agreement of a replay with a stored result from another platform (``replay_agreement``): a seed agrees when
#: its return is within ``seed_tol`` of the stored one (in units of the env's normalisation range
#: R_ref - R_low), and the replay agrees when at least ``min_fraction`` of its *stable* seeds do and the mean
#: difference is within ``max(seed_tol, 3 standard errors)``. The tolerance lies between the spread that a
#: change of platform causes and the shift that a real bug causes, both measured by
#: ``benchmarks/platform_spread.py`` (its results and the reasoning: docs/reproducibility.md).
AGREEMENT = {"seed_tol": 0.005, "min_fraction": 0.75}
#: The relative perturbation of the observations that ``chaos_probe`` uses to find episodes whose return a
#: rounding difference alone can move (a float32 product rounds at a relative 6e-8; this is a few ulps more).
JITTER = 1e-6
#: ``chaos_probe``'s tolerance, in multiples of the median seed's displacement under the jitter.
SENSITIVITY = 3.0


def chaos_probe(replayed, jittered, unit: float, *, seed_tol: float = AGREEMENT["seed_tol"]) -> dict[str, Any]:
    """How sensitive this agent's episodes are to rounding, measured on this machine.

    ``jittered`` is the same replay with every observation perturbed by a relative ``JITTER``
    (``jittered_victim``). Returns ``{"tolerance": per-seed tolerance in units of ``unit``, "chaotic": mask}``:
    the tolerance is ``max(seed_tol, SENSITIVITY × the median seed's displacement)``, so an agent whose
    returns move with rounding gets a tolerance to match, and a seed that the perturbation moves beyond it is
    *chaotic*: its value on another platform is not evidence either way."""
    import numpy as np

    moved = np.abs(np.asarray(jittered, dtype=float) - np.asarray(replayed, dtype=float)) / float(unit)
    tol = max(float(seed_tol), SENSITIVITY * float(np.median(moved)))
    return {"tolerance": tol, "chaotic": moved > tol}


def jittered_victim(victim):
    """``victim`` whose ``act`` sees every observation scaled by ``1 + JITTER`` (the chaos probe)."""
    import copy

    twin = copy.copy(victim)
    act = victim.act
    twin.act = lambda obs, *a, **k: act(obs * (1.0 + JITTER), *a, **k)
    return twin


def replay_agreement(replayed, stored, unit: float, *, chaotic=None, seed_tol: float = AGREEMENT["seed_tol"],
                     min_fraction: float = AGREEMENT["min_fraction"]) -> dict[str, Any]:
    """Does a replay on another platform agree with a stored result, episode by episode (same seeds)?

    Two checks, both must hold:

    - *seed by seed*, on the stable seeds (those not marked in ``chaotic``, see ``chaos_probe``): at least
      ``min_fraction`` of them within ``seed_tol · unit`` of the stored return (skipped when fewer than 4
      seeds are stable);
    - *in the mean*: |mean difference| at most ``max(seed_tol · unit, 3 standard errors)`` of the differences,
      which catches a systematic shift (statistics left out, another policy) even when every seed is chaotic.

    Returns ``{"ok", "within" (fraction of stable seeds within tolerance, or None), "stable" (their count),
    "tolerance" (in return units), "max_abs_diff", "mean_shift" (mean difference / unit), "mean_ok"}``."""
    import numpy as np

    got, ref = np.asarray(replayed, dtype=float), np.asarray(stored, dtype=float)
    if got.shape != ref.shape or got.ndim != 1 or not len(got):
        raise ValueError(f"a replay of {got.shape} returns cannot be compared with {ref.shape} stored ones")
    d = got - ref
    tol = float(seed_tol) * float(unit)
    stable = np.ones(len(d), bool) if chaotic is None else ~np.asarray(chaotic, dtype=bool)
    within = float(np.mean(np.abs(d[stable]) <= tol)) if stable.sum() >= 4 else None
    se = float(d.std(ddof=1) / np.sqrt(len(d))) if len(d) > 1 else 0.0
    mean_ok = bool(abs(d.mean()) <= max(tol, 3.0 * se))
    return {"ok": bool((within is None or within >= min_fraction) and mean_ok), "within": within,
            "stable": int(stable.sum()), "tolerance": tol, "max_abs_diff": float(np.abs(d).max()),
            "mean_shift": float(d.mean() / unit), "mean_ok": mean_ok}
