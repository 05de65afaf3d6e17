"""Training cost of alternating (ATLA-style) training as a multiple of plain PPO, per agent step, in one run.

    nice -n 10 python benchmarks/atla_cost.py --recipe train/ppo-atla.yaml --env Hopper-v5 --rollouts 4 \
        --repeats 3 --json benchmarks/results/atla_cost_hopper.json
    nice -n 10 python benchmarks/atla_cost.py --env LunarLanderContinuous-v3 --rollouts 4 --repeats 3 \
        --shipped-plain --json benchmarks/results/atla_cost.json

The recipe's env entry is trained interleaved plain, ATLA, plain (``--repeats K``: K ATLA runs, K + 1 plain
runs), each in a fresh Python process (same imports warmed before the clock starts, so no run pays another's
start-up), from the same ``init_from`` model, for the same ``rollouts`` agent rollouts (checked: both logs
end at the same ``num_timesteps``), torch on one thread. Plain is the same entry without its ``adversary:``
block: same n_envs, n_steps, VecEnv, updates; evaluations and checkpoints are off in both; both build their
envs without a render mode (see below).

What the numbers mean (all over the ``learn()`` call, i.e. the agent's rollouts and updates plus, for ATLA, the
adversary phases; the loading of the model and the building of the envs before it are reported apart):

- ``wall_ratio`` / ``cpu_ratio``: ATLA's wall / CPU time as a multiple of plain PPO's over the same agent
  steps. CPU is the whole process tree: the training process (less this benchmark's sampler thread) plus
  every descendant (env servers and their forks), see ``TreeCpu``. CPU is the less load-sensitive measure on
  a shared machine.
- ``steady_wall_ratio`` / ``steady_cpu_ratio``: the same without ATLA's one-off start (the adversary's build
  and initial search, then phase 0 against the initial agent), i.e. the cost per agent step of a long run:
  with N agent rollouts per phase a run of R rollouts holds R // N phases after phase 0, one per N rollouts,
  as a long run does.

Render mode: SB3's ``make_vec_env(env_id)`` (the runner's path for training without an adversary) creates
envs with ``render_mode="rgb_array"``; LunarLander then adds a particle body to its Box2D world on every
engine firing and only ages them in ``render()``, so the world grows to hundreds of bodies per episode and a
step costs ~1 ms instead of ~60 µs. The exact-snapshot envs of adversarial training have no render mode. That
made plain training look 2x dearer than ATLA; here both sides get ``env_kwargs: {render_mode: null}``.
``--shipped-plain`` adds one plain run with SB3's default, reported apart (``shipped_plain_over_plain_*``).

Output (atomic): the JSON given by ``--json`` (default benchmarks/results/atla_cost.json).
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import yaml

_PR_SET_CHILD_SUBREAPER = 36


def _proc_table() -> dict[int, tuple[int, int, float]]:
    """pid -> (ppid, start time in ticks, own CPU seconds utime + stime) of every process, from /proc."""
    tick = os.sysconf("SC_CLK_TCK")
    table = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as fh:
                    fields = fh.read().rsplit(")", 1)[1].split()
                table[int(entry)] = (int(fields[1]), int(fields[19]), (int(fields[11]) + int(fields[12])) / tick)
            except (OSError, IndexError, ValueError):
                continue
    return table


def _set_subreaper(on: bool) -> None:
    """Make this process a child subreaper (Linux): orphaned descendants are reparented to it, not to init."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_CHILD_SUBREAPER, int(on), 0, 0, 0)
    except (OSError, AttributeError):  # not Linux: orphans leave the tree (an undercount)
        pass


class TreeCpu(threading.Thread):
    """CPU seconds of this process and all its descendants, including those that nobody's RUSAGE_CHILDREN
    ever sees (env servers ignore SIGCHLD, so their forks are reaped by the kernel with their CPU time).

    Every ``period`` s it reads each descendant's own CPU from /proc and keeps the last value per process
    (pid + start time). The process is made a child subreaper, so a fork whose parent exits stays in the tree;
    such orphans are reaped here with ``wait4``, which gives their final CPU exactly. What it misses: a process
    that is born and dies between two samples, and a descendant's last ``period`` before it exits.
    ``total()`` = this process (less the sampler thread's own CPU) + the descendants.
    """

    def __init__(self, period: float = 0.2, *, subreaper: bool = True):
        super().__init__(daemon=True)
        self.period, self.stop = period, threading.Event()
        self.me = os.getpid()
        self.lock = threading.Lock()
        self.seen: dict[tuple[int, int], float] = {}
        self.orphans: dict[int, tuple[int, int]] = {}  # pid -> key, for processes first seen under another parent
        self.own_cpu = 0.0
        if subreaper:
            _set_subreaper(True)

    def sample(self) -> None:
        t = time.thread_time()
        with self.lock:
            table = _proc_table()
            tree, frontier = {}, {self.me}
            while frontier:
                frontier = {p for p, row in table.items() if row[0] in frontier and p not in tree and p != self.me}
                tree.update({p: table[p] for p in frontier})
            for pid, (ppid, start, cpu) in tree.items():
                key = (pid, start)
                self.seen[key] = max(cpu, self.seen.get(key, 0.0))
                if ppid != self.me:
                    self.orphans[pid] = key  # not our child (yet): if it is reparented to us, we reap it
            for pid, key in list(self.orphans.items()):
                if table.get(pid, (None,))[0] == self.me:
                    try:
                        got, _status, ru = os.wait4(pid, os.WNOHANG)
                    except ChildProcessError:
                        got = 0
                    if got == pid:
                        self.seen[key] = max(ru.ru_utime + ru.ru_stime, self.seen.get(key, 0.0))
                        del self.orphans[pid]
                elif pid not in table:
                    del self.orphans[pid]
        self.own_cpu += time.thread_time() - t

    def run(self) -> None:
        while not self.stop.is_set():
            self.sample()
            self.stop.wait(self.period)

    def children(self) -> float:
        return float(sum(self.seen.values()))

    def total(self) -> float:
        """Current CPU seconds of the tree (samples first)."""
        self.sample()
        return time.process_time() - self.own_cpu + self.children()


def _child(spec: dict) -> dict:
    """One training run in this (fresh) process; returns its timings."""
    import torch
    import torch._dynamo  # noqa: F401  (imported by Adam's first construction: warmed before the clock)
    from stable_baselines3 import PPO
    from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm

    from robust_rl.train import alternating, train

    torch.set_num_threads(1)
    del PPO
    tree = TreeCpu()
    tree.start()
    marks: dict[str, list] = {"learn": [], "start": [], "phases": []}
    depth = [0]

    def clock():
        return time.perf_counter(), tree.total()

    def timed(fn, key):
        def wrapper(self, *a, **kw):
            outer = depth[0] == 0 or key != "learn"
            depth[0] += key == "learn"
            w0, c0 = clock() if outer else (0, 0)
            try:
                return fn(self, *a, **kw)
            finally:
                depth[0] -= key == "learn"
                if outer:
                    w1, c1 = clock()
                    marks[key].append({"wall_s": w1 - w0, "cpu_s": c1 - c0})
        return wrapper

    OnPolicyAlgorithm.learn = timed(OnPolicyAlgorithm.learn, "learn")
    alternating.AlternatingCallback._build_adversary = timed(alternating.AlternatingCallback._build_adversary, "start")
    alternating.AlternatingCallback.run_phase = timed(alternating.AlternatingCallback.run_phase, "phases")
    load0 = os.getloadavg()[0]
    w0, c0 = clock()
    run = train(spec["recipe"], spec["env"], timesteps=spec["timesteps"], out=spec["out"], name=spec["name"],
                progress=False, threads=1)
    w1, c1 = clock()
    tree.stop.set()
    done = json.loads((run / "done.json").read_text())
    states = sorted((run / "atla").glob("phase-*/state.json")) if (run / "atla").is_dir() else []
    adv_steps = json.loads(states[-1].read_text())["adversary_timesteps"] if states else 0
    learn = marks["learn"][0]
    return {"kind": spec["kind"], "wall_s": w1 - w0, "cpu_s": c1 - c0, "learn_wall_s": learn["wall_s"],
            "learn_cpu_s": learn["cpu_s"], "children_cpu_s": tree.children(), "descendants_seen": len(tree.seen),
            "sampler_cpu_s": tree.own_cpu, "agent_timesteps": int(done["num_timesteps"]),
            "adversary_timesteps": int(adv_steps), "start": marks["start"], "phases": marks["phases"],
            "loadavg_1m_start": load0, "loadavg_1m_end": os.getloadavg()[0]}


def _run_child(spec: dict, tmp: Path) -> dict:
    spec_path, out_path = tmp / f"{spec['name']}.spec.json", tmp / f"{spec['name']}.out.json"
    spec_path.write_text(json.dumps({**spec, "result": str(out_path)}))
    subprocess.run([sys.executable, __file__, "--_child", str(spec_path)], check=True)
    return json.loads(out_path.read_text())


def _mean(xs) -> float:
    xs = list(xs)
    return sum(xs) / len(xs)


def summarise(runs: list[dict]) -> dict:
    """Ratios from the runs' timings: plain = the mean of the plain runs, ATLA = the mean of the ATLA runs;
    steady removes each ATLA run's start (adversary build + initial search) and phase 0."""
    plain, atla = [r for r in runs if r["kind"] == "plain"], [r for r in runs if r["kind"] == "atla"]
    steps = {r["agent_timesteps"] for r in runs}
    if len(steps) != 1:
        raise ValueError(f"runs took different numbers of agent steps {sorted(steps)}: the ratio would compare "
                         "unequal work")
    out = {"agent_timesteps": steps.pop()}
    for unit in ("wall", "cpu"):
        p = _mean(r[f"learn_{unit}_s"] for r in plain)
        a = _mean(r[f"learn_{unit}_s"] for r in atla)
        once = _mean(sum(s[f"{unit}_s"] for s in r["start"]) + (r["phases"][0][f"{unit}_s"] if r["phases"] else 0.0)
                     for r in atla)
        out[f"plain_{unit}_s"], out[f"atla_{unit}_s"], out[f"atla_start_{unit}_s"] = p, a, once
        out[f"{unit}_ratio"], out[f"steady_{unit}_ratio"] = a / p, (a - once) / p
        out[f"phase_share_of_atla_{unit}"] = _mean(sum(s[f"{unit}_s"] for s in r["phases"]) / r[f"learn_{unit}_s"]
                                                   for r in atla)
    out["plain_drift_wall"] = plain[-1]["learn_wall_s"] / plain[0]["learn_wall_s"]
    out["plain_drift_cpu"] = plain[-1]["learn_cpu_s"] / plain[0]["learn_cpu_s"]
    return out


def _shipped(runs: list[dict]) -> dict:
    """The shipped-plain run (render mode left to SB3) against the plain runs, if there is one."""
    shipped = [r for r in runs if r["kind"] == "shipped_plain"]
    if not shipped:
        return {}
    plain = [r for r in runs if r["kind"] == "plain"]
    return {f"shipped_plain_{u}_s": shipped[0][f"learn_{u}_s"] for u in ("wall", "cpu")} | {
        f"shipped_plain_over_plain_{u}": shipped[0][f"learn_{u}_s"] / _mean(r[f"learn_{u}_s"] for r in plain)
        for u in ("wall", "cpu")}


def _rounded(obj):
    if isinstance(obj, float):
        return round(obj, 3)
    if isinstance(obj, dict):
        return {k: _rounded(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_rounded(v) for v in obj]
    return obj


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recipe", default="train/ppo-atla.yaml")
    ap.add_argument("--env", default="LunarLanderContinuous-v3")
    ap.add_argument("--rollouts", type=int, default=4, help="agent rollouts per run")
    ap.add_argument("--repeats", type=int, default=1, help="ATLA runs (interleaved with repeats + 1 plain runs)")
    ap.add_argument("--json", default="benchmarks/results/atla_cost.json")
    ap.add_argument("--shipped-plain", action="store_true",
                    help="one more plain run, last, with the runner's default render mode (as `robust-rl train` "
                         "builds plain envs today); reported apart, not in the ratios")
    ap.add_argument("--_child", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args._child:
        spec = json.loads(Path(args._child).read_text())
        Path(spec["result"]).write_text(json.dumps(_child(spec)))
        return 0

    from robust_rl.train import alternating
    from robust_rl.train.recipes import load_recipe_file

    data = load_recipe_file(args.recipe)
    if args.env not in data:
        raise SystemExit(f"{args.recipe} has no entry for {args.env!r}")
    entry = {**(data.get("default") or {}), **data[args.env]}
    entry["eval_freq"] = entry["checkpoint_freq"] = 10**9  # no evaluations or checkpoints in the timing
    entry["env_kwargs"] = {**(entry.get("env_kwargs") or {}), "render_mode": None}  # see the docstring
    plain = {k: v for k, v in entry.items() if k != "adversary"}
    shipped = {**plain, "env_kwargs": {k: v for k, v in plain["env_kwargs"].items() if k != "render_mode"}}
    timesteps = args.rollouts * int(entry.get("n_envs", 1)) * int(entry["n_steps"])
    per_phase = int(((entry.get("adversary") or {}).get("atla") or {}).get(
        "agent_rollouts", alternating.ATLA_DEFAULTS["agent_rollouts"]))
    kinds = ["plain"] + ["atla", "plain"] * args.repeats + ["shipped_plain"] * args.shipped_plain
    load_before = os.getloadavg()
    t0 = time.time()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        recipes = {"plain": tmp / "plain.yaml", "atla": tmp / "atla.yaml", "shipped_plain": tmp / "shipped.yaml"}
        recipes["plain"].write_text(yaml.safe_dump({args.env: plain}))
        recipes["atla"].write_text(yaml.safe_dump({args.env: entry}))
        recipes["shipped_plain"].write_text(yaml.safe_dump({args.env: shipped}))
        runs = []
        for i, kind in enumerate(kinds):
            spec = {"kind": kind, "recipe": str(recipes[kind]), "env": args.env, "timesteps": timesteps,
                    "out": str(tmp), "name": f"{i}-{kind}"}
            runs.append(_run_child(spec, tmp))
            print(f"{kind}: learn {runs[-1]['learn_wall_s']:.1f} s wall, {runs[-1]['learn_cpu_s']:.1f} CPU-s",
                  file=sys.stderr, flush=True)
    result = {
        "recipe": args.recipe, "env_id": args.env, "rollouts": args.rollouts, "agent_rollouts_per_phase": per_phase,
        "phases_per_atla_run": len(runs[1]["phases"]), "order": kinds, **summarise(runs), **_shipped(runs),
        "runs": runs,
        "loadavg_before": list(load_before), "loadavg_after": list(os.getloadavg()), "cpus": os.cpu_count(),
        "torch_threads": 1, "elapsed_s": time.time() - t0, "python": sys.version.split()[0],
        "command": "python benchmarks/atla_cost.py " + " ".join(
            f"--{k} {v}" for k, v in (("recipe", args.recipe), ("env", args.env), ("rollouts", args.rollouts),
                                      ("repeats", args.repeats), ("json", args.json))) + (
            " --shipped-plain" if args.shipped_plain else ""),
        "note": "ratios: ATLA over plain PPO per agent step, over learn() (agent rollouts + updates + adversary "
                "phases); cpu = the whole process tree (training process + env servers and their forks, "
                "/proc-sampled every 0.2 s, orphans reaped); steady_* without ATLA's start (adversary build + "
                "initial search + phase 0). Both sides build envs with render_mode None.",
    }
    result = _rounded(result)
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp_out = out.with_suffix(".tmp")
    tmp_out.write_text(json.dumps(result, indent=1) + "\n")
    os.replace(tmp_out, out)
    print(json.dumps({k: v for k, v in result.items() if k != "runs"}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
