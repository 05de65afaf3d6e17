"""Training cost of the worst-case-aware NAF critic (train/ddqn-robust.yaml) as a multiple of plain NAF training.

Both arms are the recipe's fine-tune of ``zoo:ddqn-LunarLanderContinuous-v3`` with the same seed, steps and
gradient updates; "plain" sets ``robust_weight: 0`` (the target is the plain double-Q target and the worst-case
solver is not called), "robust" keeps the recipe's weight and radius. ``learning_starts`` is lowered to
``--learning-starts`` so that almost every step is a gradient step, as in the long run after its warm-up.
Arms run interleaved (plain, robust, plain, ...: ``--repeats`` robust runs, one more plain), each through the
runner in this process; the ratios are of the runner's own ``done.json`` CPU and wall times (its learn() call),
over the same steps, so they are measured in one run on the same machine state.

    python benchmarks/naf_robust_cost.py --timesteps 3000 --repeats 2 --json benchmarks/results/naf_robust_cost.json
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
from pathlib import Path

import yaml

ENV = "LunarLanderContinuous-v3"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recipe", default="train/ddqn-robust.yaml")
    ap.add_argument("--timesteps", type=int, default=3000)
    ap.add_argument("--learning-starts", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--json", default="benchmarks/results/naf_robust_cost.json")
    args = ap.parse_args()

    import torch

    from robust_rl.train import train
    from robust_rl.train.recipes import load_recipe_file

    torch.set_num_threads(1)
    data = load_recipe_file(args.recipe)
    entry = {**(data.get("default") or {}), **data[ENV], "learning_starts": args.learning_starts,
             "eval_freq": 10**9, "checkpoint_freq": 10**9}
    arms = {"plain": {**entry, "robust_weight": 0.0}, "robust": entry}
    order = ["plain", "robust"] * args.repeats + ["plain"]
    runs: list[dict] = []
    with tempfile.TemporaryDirectory() as tmp:
        for i, arm in enumerate(order):
            recipe = Path(tmp) / f"{arm}.yaml"
            recipe.write_text(yaml.safe_dump({ENV: arms[arm]}))
            run = train(recipe, ENV, seed=0, timesteps=args.timesteps, out=tmp, name=f"{arm}-{i}", progress=False)
            done = json.loads((run / "done.json").read_text())
            runs.append({"arm": arm, "wall_s": done["wall_s"], "cpu_s": done["cpu_s"],
                         "timesteps": done["num_timesteps"]})
            print(runs[-1], flush=True)

    def med(arm, key):
        return statistics.median(r[key] for r in runs if r["arm"] == arm)

    out = {"recipe": args.recipe, "env_id": ENV, "timesteps": args.timesteps,
           "learning_starts": args.learning_starts, "robust_eps": entry.get("robust_eps"),
           "robust_weight": entry.get("robust_weight"), "order": order, "runs": runs,
           "cpu_ratio": round(med("robust", "cpu_s") / med("plain", "cpu_s"), 3),
           "wall_ratio": round(med("robust", "wall_s") / med("plain", "wall_s"), 3),
           "load_avg": [round(x, 2) for x in os.getloadavg()]}
    print({k: out[k] for k in ("cpu_ratio", "wall_ratio", "load_avg")})
    tmp_path = Path(args.json).with_suffix(".tmp")
    tmp_path.write_text(json.dumps(out, indent=1))
    os.replace(tmp_path, args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
