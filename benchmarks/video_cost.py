"""Cost of filming an attack: ``record_attack_video`` against the same two episodes evaluated without video.

For each (agent, env), in one run: ``evaluate`` of the nominal and the attacked episode (seed 0, ``--steps``
cap), then ``record_attack_video`` of the same two episodes, split into filming (both episodes with a render
per step), composing the side-by-side frames and encoding MP4 + GIF. The ratio is video wall / evaluation wall,
measured back to back; the load average is recorded because the machine is shared. Usage:

    python benchmarks/video_cost.py [--steps 100] [--json benchmarks/results/video_cost.json]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time

import torch

from robust_rl.agents import load_agent
from robust_rl.attacks import make_attack
from robust_rl.eval import evaluate
from robust_rl.report.video import record_attack_video

CASES = (("zoo:ppo-LunarLanderContinuous-v3", "LunarLanderContinuous-v3"), ("zoo:ppo-Hopper-v5", "Hopper-v5"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--size", type=int, default=200)
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    torch.set_num_threads(1)
    rows = []
    for agent, env_id in CASES:
        victim = load_agent(agent)
        attack = lambda: make_attack("las", budget=0.5, horizon=5)  # noqa: E731
        evaluate(victim, env_id, None, episodes=1, seed=0, max_steps=5)  # warm caches
        t0 = time.perf_counter()
        nominal = evaluate(victim, env_id, None, episodes=1, seed=0, max_steps=args.steps)
        attacked = evaluate(victim, env_id, attack(), episodes=1, seed=0, max_steps=args.steps)
        eval_s = time.perf_counter() - t0
        with tempfile.TemporaryDirectory() as tmp:
            video = record_attack_video(victim, env_id, attack(), seed=0, out_dir=tmp, max_steps=args.steps,
                                        size=args.size)
            sizes = {k: os.path.getsize(p) for k, p in video.files.items()}
        same = (video.nominal["return"] == nominal.records[0]["return"]
                and video.attacked["return"] == attacked.records[0]["return"])
        row = {"agent": agent, "env_id": env_id, "steps": args.steps, "frames": video.frames, "size": args.size,
               "eval_s": round(eval_s, 3), **video.wall_s, "ratio": round(video.wall_s["total_s"] / eval_s, 2),
               "ms_per_frame": round(1000 * video.wall_s["total_s"] / video.frames, 1), "bytes": sizes,
               "same_returns_as_evaluate": same, "gl": video.config.get("gl")}
        rows.append(row)
        print(json.dumps(row), flush=True)
    load = [round(x, 2) for x in os.getloadavg()]
    print(f"load average at the end: {load} (2 cores)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"rows": rows, "load_average": load, "command": "python benchmarks/video_cost.py "
                       f"--steps {args.steps} --size {args.size}"}, f, indent=1)


if __name__ == "__main__":
    main()
