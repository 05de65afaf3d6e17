"""Does memory help? The same short ATLA fine-tune with and without the previous executed action in the observation.

    python benchmarks/memory_ab.py --out results/memory-lunarlander --timesteps 24576

Both arms fine-tune zoo:ppo-LunarLanderContinuous-v3 with train/ppo-atla.yaml's LunarLander entry (same seed,
same schedule), shortened to ``--timesteps`` and with LAS's weight set to 0 in both (LunarLander LAS rolls out
inside its env server on raw observations, which a memory agent cannot use). The memory arm
(``prev_action: true``) starts from the same network with two zero input columns for the appended action, so
both arms start from exactly the vanilla policy. Then each final agent (and the vanilla one, for reference) is
evaluated on the same episode seeds: nominal, random (b = B / sqrt(H)) and a universal perturbation fitted
against that agent (the threat's suite options; fit seeds disjoint from the evaluation seeds), at the grid's
middle budget. Output: ``<out>/result.json`` (atomic), run folders under ``--runs``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
import yaml

ENV = "LunarLanderContinuous-v3"


def memory_init(out: Path) -> Path:
    """The vanilla zoo model with zero input columns for the appended action (acts exactly as vanilla)."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    from robust_rl.agents.loading import resolve_agent_path
    from robust_rl.envs.prev_action import PrevActionEnv

    vanilla = PPO.load(resolve_agent_path("zoo:ppo-LunarLanderContinuous-v3"), device="cpu")
    env = make_vec_env(ENV, n_envs=1, wrapper_class=PrevActionEnv)
    model = PPO("MlpPolicy", env, policy_kwargs=vanilla.policy_kwargs, device="cpu", seed=0,
                **{k: getattr(vanilla, k) for k in ("n_steps", "batch_size", "gamma", "gae_lambda", "n_epochs",
                                                      "ent_coef")})
    src, dst = vanilla.policy.state_dict(), model.policy.state_dict()
    with torch.no_grad():
        for key, value in src.items():
            if dst[key].shape == value.shape:
                dst[key].copy_(value)
            else:  # first layers: (hidden, obs) -> (hidden, obs + d), new columns zero
                dst[key].zero_()
                dst[key][:, : value.shape[1]].copy_(value)
    model.policy.load_state_dict(dst)
    path = out / "init-memory.zip"
    model.save(path)
    env.close()
    return path


def evaluate_arm(victim, budget: float, threat, episodes: int, seed: int) -> dict:
    from robust_rl.attacks import make_attack
    from robust_rl.eval import evaluate
    from robust_rl.eval.universal_fit import fit_universal

    t0 = time.perf_counter()
    nominal = evaluate(victim, ENV, None, episodes=episodes, seed=seed)
    rand = evaluate(victim, ENV, make_attack("random", budget=threat.step_cap(budget), spatial=threat.spatial,
                                             seed=seed), episodes=episodes, seed=seed)
    u = fit_universal(victim, ENV, budget=budget, horizon=threat.horizon, spatial=threat.spatial,
                      temporal=threat.temporal, eval_seed=seed, **threat.options("universal"))
    uni = evaluate(victim, ENV, u, episodes=episodes, seed=seed)
    return {"nominal": nominal.mean_return, "random": rand.mean_return, "universal": uni.mean_return,
            "per_seed": {"nominal": [r["return"] for r in nominal.records],
                         "random": [r["return"] for r in rand.records],
                         "universal": [r["return"] for r in uni.records]},
            "worst_per_seed_mean": float(np.mean(np.minimum.reduce(
                [np.array([r["return"] for r in x.records]) for x in (rand, uni)]))),
            "eval_wall_s": round(time.perf_counter() - t0, 1)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="results/memory-lunarlander")
    ap.add_argument("--runs", default="runs/memory-ab")
    ap.add_argument("--timesteps", type=int, default=24576)
    ap.add_argument("--budget", type=float, default=1.5)
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    from robust_rl.agents import load_agent
    from robust_rl.attacks.threat import load_threat
    from robust_rl.envs.prev_action import PrevActionPipeline
    from robust_rl.train import train
    from robust_rl.train.recipes import load_recipe_file

    out, runs = Path(args.out), Path(args.runs)
    out.mkdir(parents=True, exist_ok=True)
    runs.mkdir(parents=True, exist_ok=True)
    data = load_recipe_file("train/ppo-atla.yaml")
    entry = {**(data.get("default") or {}), **data[ENV]}
    entry["adversary"] = {**entry["adversary"], "atla": {
        **entry["adversary"]["atla"], "weights": {**entry["adversary"]["atla"]["weights"], "las": 0.0}}}
    entry["eval_freq"] = 10**9
    arms = {"plain": dict(entry), "memory": {**entry, "prev_action": True,
                                              "init_from": str(memory_init(runs).resolve())}}
    threat = load_threat("action-l2l2-h5")
    result = {"env_id": ENV, "budget": args.budget, "timesteps": args.timesteps, "episodes": args.episodes,
              "eval_seed": args.seed, "threat": "action-l2l2-h5", "arms": {},
              "loadavg_start": [round(x, 2) for x in os.getloadavg()]}
    for name, hp in [("vanilla", None), *arms.items()]:
        if hp is None:
            victim = load_agent("zoo:ppo-LunarLanderContinuous-v3")
            run_info = {"model": "zoo:ppo-LunarLanderContinuous-v3"}
        else:
            recipe = runs / f"{name}.yaml"
            recipe.write_text(yaml.safe_dump({ENV: hp}))
            t0 = time.perf_counter()
            run = train(recipe, ENV, seed=args.seed, timesteps=args.timesteps, out=runs, name=name, progress=False)
            run_info = {"run": run.name, "train_wall_s": round(time.perf_counter() - t0, 1),
                        "done": json.loads((run / "done.json").read_text())}
            victim = load_agent(str(run / "model.zip"), "ppo")
            if name == "memory":
                victim.obs_pipeline = PrevActionPipeline()
        result["arms"][name] = {**run_info, **evaluate_arm(victim, args.budget, threat, args.episodes, args.seed)}
        tmp = out / "result.tmp"
        tmp.write_text(json.dumps(result, indent=1))
        os.replace(tmp, out / "result.json")
        print(name, {k: result["arms"][name][k] for k in ("nominal", "random", "universal")}, flush=True)
    result["loadavg_end"] = [round(x, 2) for x in os.getloadavg()]
    (out / "result.tmp").write_text(json.dumps(result, indent=1))
    os.replace(out / "result.tmp", out / "result.json")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
