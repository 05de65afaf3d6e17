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
        "command": (run / "command.txt").read_text().strip() if (run / "command.txt").is_file() else None,
        "mean_return": round(s["mean"], 2), "std_return": round(s["std"], 2), "median_return": round(s["median"], 2),
        "min_return": round(s["min"], 2), "max_return": round(s["max"], 2), "mean_length": round(s["mean_length"], 1),
        "episodes": episodes, "eval_seed": seed, "deterministic": True, "target": target,
        "meets_target": None if target is None else bool(s["mean"] >= target),
        "eval_wall_s": round(time.time() - t0, 1), "notes": notes,
        "returns": [round(float(r), 3) for r in result.returns],
        "sha256": {"model.zip": sha256(model)},
        "versions": _versions(), "code": __import__("robust_rl").code_version(), "created": time.strftime("%Y-%m-%d"),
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
