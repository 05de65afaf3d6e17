"""Training cost of alternating (ATLA-style) training as a multiple of plain training, measured in one run.

    python benchmarks/atla_cost.py --recipe train/ppo-atla.yaml --env LunarLanderContinuous-v3 --rollouts 4

Runs the recipe's env entry three times in this process, interleaved so that load drift hits both sides:
plain (the same entry without its ``adversary:`` block), ATLA (the entry as is), plain again; each for
``rollouts`` agent rollouts from the same ``init_from`` model, with torch on one thread. Reports env steps per
second of each, the ratio (the ATLA run's wall time as a multiple of plain, over the same agent
steps), the split of the ATLA run into adversary phases (adversary PPO + universal refit + phase save) and the
rest (the agent's rollouts with the population in the loop, its updates), and the load average before and
after. The ATLA run includes its phase 0 (the adversary's first training, at training start), so with N agent
rollouts per phase and R rollouts it holds 1 + R // N phases; ``steady_ratio`` removes the extra phase 0
(the cost per agent step of a long run). Output: benchmarks/results/atla_cost.json (atomic).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import tempfile
import threading
import time
from pathlib import Path

import yaml


def _cpu() -> float:
    """CPU seconds of this process plus its reaped children."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def _descendants_cpu() -> dict[int, float]:
    """Cumulative CPU seconds (utime + stime) of every live descendant of this process, from /proc."""
    tick = os.sysconf("SC_CLK_TCK")
    stats = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as fh:
                    fields = fh.read().rsplit(")", 1)[1].split()
                stats[int(entry)] = (int(fields[1]), (int(fields[11]) + int(fields[12])) / tick)
            except (OSError, IndexError, ValueError):
                continue
    me, out, frontier = os.getpid(), {}, {os.getpid()}
    while frontier:
        frontier = {pid for pid, (ppid, _c) in stats.items() if ppid in frontier and pid not in out and pid != me}
        out.update({pid: stats[pid][1] for pid in frontier})
    return out


class TreeCpu(threading.Thread):
    """Samples the descendants' CPU every ``period`` s; ``total()`` = the last value seen per pid (a process
    that lives shorter than a period is missed: an undercount, reported as such)."""

    def __init__(self, period: float = 0.5):
        super().__init__(daemon=True)
        self.period, self.seen, self.stop = period, {}, threading.Event()

    def run(self) -> None:
        while not self.stop.is_set():
            self.seen.update(_descendants_cpu())
            self.stop.wait(self.period)

    def total(self) -> float:
        return float(sum(self.seen.values()))


def _timed_train(recipe_path: Path, env_id: str, timesteps: int, out: Path, name: str) -> dict:
    from robust_rl.train import train

    sampler = TreeCpu()
    sampler.start()
    t0, c0 = time.perf_counter(), resource.getrusage(resource.RUSAGE_SELF)
    train(recipe_path, env_id, timesteps=timesteps, out=out, name=name, progress=False, threads=1)
    c1 = resource.getrusage(resource.RUSAGE_SELF)
    sampler.stop.set()
    sampler.join()
    own = (c1.ru_utime + c1.ru_stime) - (c0.ru_utime + c0.ru_stime)
    return {"wall_s": time.perf_counter() - t0, "cpu_s": own + sampler.total(), "cpu_own_s": own,
            "cpu_children_s": sampler.total()}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recipe", default="train/ppo-atla.yaml")
    ap.add_argument("--env", default="LunarLanderContinuous-v3")
    ap.add_argument("--rollouts", type=int, default=4, help="agent rollouts per run")
    ap.add_argument("--json", default="benchmarks/results/atla_cost.json")
    args = ap.parse_args()

    from robust_rl.train import alternating
    from robust_rl.train.recipes import load_recipe_file, resolve_recipe

    hp = resolve_recipe(args.recipe, args.env)
    rollout = int(hp.get("n_envs", 1)) * int(hp["n_steps"])
    timesteps = args.rollouts * rollout
    data = load_recipe_file(args.recipe)
    entry = {**(data.get("default") or {}), **data[args.env]}
    entry["eval_freq"] = entry["checkpoint_freq"] = 10**9  # no evaluations or checkpoints in the timing
    plain = {k: v for k, v in entry.items() if k != "adversary"}
    phase_s: list[float] = []
    original = alternating.AlternatingCallback.run_phase

    def timed_phase(self):
        t = time.perf_counter()
        original(self)
        phase_s.append(time.perf_counter() - t)

    alternating.AlternatingCallback.run_phase = timed_phase
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "plain.yaml").write_text(yaml.safe_dump({args.env: plain}))
        (tmp / "atla.yaml").write_text(yaml.safe_dump({args.env: entry}))
        runs = {"plain_1": _timed_train(tmp / "plain.yaml", args.env, timesteps, tmp, "p1"),
                "atla": _timed_train(tmp / "atla.yaml", args.env, timesteps, tmp, "a"),
                "plain_2": _timed_train(tmp / "plain.yaml", args.env, timesteps, tmp, "p2")}
    load_after = os.getloadavg()
    plain_wall = (runs["plain_1"]["wall_s"] + runs["plain_2"]["wall_s"]) / 2
    atla_wall = runs["atla"]["wall_s"]
    n_rollouts_per_phase = int(((entry.get("adversary") or {}).get("atla") or {}).get(
        "agent_rollouts", alternating.ATLA_DEFAULTS["agent_rollouts"]))
    mean_phase = sum(phase_s) / max(len(phase_s), 1)
    steady = (atla_wall - mean_phase) / plain_wall if phase_s else None
    result = {
        "recipe": args.recipe, "env_id": args.env, "agent_timesteps": timesteps, "rollouts": args.rollouts,
        "agent_rollouts_per_phase": n_rollouts_per_phase, "phases": len(phase_s),
        "runs": {k: {kk: round(vv, 2) for kk, vv in v.items()} for k, v in runs.items()},
        "plain_steps_per_s": round(timesteps / plain_wall, 1), "atla_steps_per_s": round(timesteps / atla_wall, 1),
        "ratio": round(atla_wall / plain_wall, 3), "steady_ratio": None if steady is None else round(steady, 3),
        "cpu_ratio": round(runs["atla"]["cpu_s"] / ((runs["plain_1"]["cpu_s"] + runs["plain_2"]["cpu_s"]) / 2), 3),
        "phase_wall_s": [round(s, 2) for s in phase_s],
        "phase_share_of_atla_wall": round(sum(phase_s) / atla_wall, 3),
        "plain_drift": round(runs["plain_2"]["wall_s"] / runs["plain_1"]["wall_s"], 3),
        "loadavg_before": [round(x, 2) for x in load_before], "loadavg_after": [round(x, 2) for x in load_after],
        "cpus": os.cpu_count(), "torch_threads": 1,
        "note": "ratio = ATLA wall / mean plain wall over the same agent steps (interleaved plain, ATLA, plain); "
                "cpu_ratio the same with CPU time (this process + its env-server children, sampled from /proc every "
                "0.5 s), the less load-sensitive of the two on a shared machine",
    }
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp_out = out.with_suffix(".tmp")
    tmp_out.write_text(json.dumps(result, indent=1))
    os.replace(tmp_out, out)
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
