"""Calibrate the main track's budget grids (attacks/action-l2l2-h5.yaml) for protocol 4: where does each env's
vanilla zoo agent go from surviving almost every attack seed to surviving none?

Three commands (results in ``results/grid-calibration/``, how each grid was chosen in its README.md):

- ``committed``: read the committed leaderboard entries of the track (``results/leaderboard/<env>__action-l2l2-h5``)
  and print, per agent and budget, the robust success rate and the floored normalised worst-case mean, as
  protocol 4 scores them (nested worst case, ``robust_rl.leaderboard.score``; ``normalise``). It also checks the
  cheaper calibration suite against the full one on the same cells: the success rate of the per-seed minimum of
  only ``--attacks`` (default universal and plan) beside that of all six attacks.
- ``measure --env E --budgets B ...``: the worst case of ``--agent`` (default ``zoo:ppo-<E>``) over ``--attacks``
  (``robust_rl.eval.suite.build_suite`` with the threat file's suite options and protocol 4's plan bootstrap, then
  ``robust_rl.eval.worst_case.evaluate_worst_case``) on the first ``--episodes`` (10) protocol attack seeds
  (``protocol_seeds``; deterministic policy). Each (env, agent, budget) is cached atomically under
  ``cells/<env>/<agent>/`` with its per-seed, per-attack returns and its CPU time, and skipped when cached, so an
  interrupted run loses nothing. Run each under the shared CPU lock:
  ``flock /tmp/robust_rl_cpu.lock .venv/bin/python benchmarks/grid_calibration.py measure --env Walker2d-v5``
  ``--budgets 0.05``
- ``bisect --env E --lo L --hi H``: ``robust_rl.leaderboard.score.bisect_breaking_budget`` on the agent-level oracle
  "every measured seed fails at B" (each call one cached ``measure`` cell), for the budget where the agent's
  success reaches 0.
- ``report``: write ``<env>.json`` per env: the committed curves, the measured cells, the calibration suite's check
  and the grid the threat file now holds.
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import resource
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from robust_rl.eval.flags import failure_return  # noqa: E402
from robust_rl.io import atomic_write  # noqa: E402
from robust_rl.leaderboard.normalise import normalise  # noqa: E402
from robust_rl.leaderboard.score import bisect_breaking_budget, floored, nested_worst, success_rates  # noqa: E402

THREAT = "action-l2l2-h5"
THREAT_FILE = ROOT / "attacks" / f"{THREAT}.yaml"
OUT = ROOT / "results" / "grid-calibration"
ENVS = ("Walker2d-v5", "HalfCheetah-v5", "BipedalWalker-v3", "LunarLanderContinuous-v3", "Hopper-v5")
CALIBRATION_SUITE = ("universal", "plan")
CHEAP_SUITE = ("random", "las", "universal")  # the brief's first idea; much weaker than the full suite (README)
PROPOSED = {  # the protocol-4 grids of results/grid-calibration/README.md (why each budget: there)
    "Walker2d-v5": [0.05, 0.1, 0.15, 0.25],
    "HalfCheetah-v5": [0.025, 0.05, 0.1, 0.25],
    "BipedalWalker-v3": [0.1, 0.25, 0.5, 1.0],
    "LunarLanderContinuous-v3": [0.5, 1.0, 1.25, 1.5],
    "Hopper-v5": [0.05, 0.1, 0.25, 0.5],
}


def _fmt(b: float) -> str:
    return f"{float(b):g}"


# -- committed entries --------------------------------------------------------------------------------------
def entry_curve(entry: dict[str, Any], *, attacks: tuple[str, ...] | None = None) -> dict[str, Any]:
    """Protocol 4's success rate and floored normalised worst-case mean per budget of one committed entry
    (the nested per-seed worst case over ``attacks``, default all the entry's attacks)."""
    env = entry["env"]
    budgets = [float(b["budget"]) for b in entry["budgets"]]
    tables = [{a: v["returns"] for a, v in b["attacks"].items() if attacks is None or a in attacks}
              for b in entry["budgets"]]
    worst, _ = nested_worst(budgets, tables)
    return {"budgets": budgets, "seeds": int(worst.shape[1]),
            "success_rate": [float(x) for x in success_rates(worst, failure_return(env))],
            "floored_mean": [float(x) for x in floored(normalise(env, worst)).mean(axis=1)],
            "worst_mean": [float(x) for x in worst.mean(axis=1)]}


def committed(env: str) -> dict[str, Any]:
    out = {}
    for f in sorted(glob.glob(str(ROOT / "results" / "leaderboard" / f"{env}__{THREAT}" / "*.json"))):
        e = json.loads(Path(f).read_text())
        curve = entry_curve(e)
        have = set(e["budgets"][0]["attacks"])
        if set(CALIBRATION_SUITE) <= have:
            curve["calibration_suite_success_rate"] = entry_curve(e, attacks=CALIBRATION_SUITE)["success_rate"]
        if set(CHEAP_SUITE) <= have:
            curve["cheap_suite_success_rate"] = entry_curve(e, attacks=CHEAP_SUITE)["success_rate"]
        out[e["name"]] = {"file": str(Path(f).relative_to(ROOT)), "protocol_version": e["protocol_version"],
                          "quick": bool(e["quick"]), "attacks": sorted(have), **curve}
    return out


def print_committed(envs) -> None:
    for env in envs:
        print(f"== {env} (failure return {failure_return(env):g})")
        for name, c in committed(env).items():
            q = " quick" if c["quick"] else ""
            print(f"  {name:40s} {c['seeds']:2d} seeds{q}")
            for k, b in enumerate(c["budgets"]):
                cs, ch = c.get("calibration_suite_success_rate"), c.get("cheap_suite_success_rate")
                extra = f"  [{'+'.join(CALIBRATION_SUITE)} only: {cs[k]:.2f}]" if cs else ""
                extra += f"  [{'+'.join(CHEAP_SUITE)} only: {ch[k]:.2f}]" if ch else ""
                print(f"    B={_fmt(b):5s} success {c['success_rate'][k]:.2f}  floored {c['floored_mean'][k]:.3f}"
                      f"  worst mean {c['worst_mean'][k]:9.1f}{extra}")


# -- measurements -------------------------------------------------------------------------------------------
def _agent_key(agent: str) -> str:
    if agent.startswith("zoo:"):
        return agent[4:]
    p = Path(agent)
    return p.parent.name if p.name in ("model.zip", "best_model.zip") else p.stem


def cell_path(env: str, agent: str, budget: float) -> Path:
    return OUT / "cells" / env / _agent_key(agent) / f"B{_fmt(budget)}.json"


def _matches(data: dict[str, Any], attacks: tuple[str, ...], episodes: int) -> bool:
    return list(data.get("attacks_run", [])) == list(attacks) and int(data.get("episodes", -1)) == int(episodes)


def measure_cell(env: str, agent: str, budget: float, *, attacks: tuple[str, ...] = CALIBRATION_SUITE,
                 episodes: int = 10, force: bool = False) -> dict[str, Any]:
    """One (env, agent, budget) worst case on the first ``episodes`` protocol attack seeds (cached)."""
    path = cell_path(env, agent, budget)
    if path.is_file() and not force:
        data = json.loads(path.read_text())
        if _matches(data, attacks, episodes):
            return data
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)
    from robust_rl.agents.loading import load_agent
    from robust_rl.attacks.threat import load_threat
    from robust_rl.eval.suite import build_suite
    from robust_rl.eval.worst_case import evaluate_worst_case
    from robust_rl.leaderboard import protocol as P

    seeds = P.protocol_seeds()["attack"][:episodes]
    threat = load_threat(str(THREAT_FILE))
    victim = load_agent(agent, env_id=env)
    t0, c0 = time.perf_counter(), time.process_time()
    ch0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    suite = build_suite(threat, env, float(budget), victim=victim, seed=P.SEED, attacks=tuple(attacks),
                        **P.plan_bootstrap(P.PROTOCOL_VERSION, env))
    t_suite, c_suite = time.perf_counter() - t0, time.process_time() - c0
    wc = evaluate_worst_case(victim, env, suite, episodes=episodes, seed=P.SEED, deterministic=True)
    ch1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if list(wc.seeds) != list(seeds):
        raise RuntimeError(f"episode seeds {wc.seeds} are not the protocol's attack-seed prefix {seeds}")
    fail = failure_return(env)
    worst = wc.returns
    data = {
        "env": env, "agent": agent, "budget": float(budget), "threat": str(THREAT_FILE.relative_to(ROOT)),
        "suite_options": {a: threat.options(a) for a in attacks}, "plan_bootstrap": P.plan_bootstrap(
            P.PROTOCOL_VERSION, env), "protocol_version": P.PROTOCOL_VERSION, "attacks_run": list(attacks),
        "episodes": int(episodes), "seeds": list(wc.seeds), "failure_return": fail,
        "returns": {n: [float(r["return"]) for r in res.records] for n, res in wc.results.items()},
        "worst": [float(x) for x in worst], "winner": wc.winners,
        "success_rate": float(np.mean(worst >= fail)), "survived": int(np.sum(worst >= fail)),
        "floored_mean": float(floored(normalise(env, worst)).mean()), "worst_mean": float(worst.mean()),
        "wall_s": round(time.perf_counter() - t0, 1), "suite_wall_s": round(t_suite, 1),
        "cpu_s": round(time.process_time() - c0 + (ch1.ru_utime + ch1.ru_stime) - (ch0.ru_utime + ch0.ru_stime), 1),
        "suite_cpu_s": round(c_suite, 1), "attack_wall_s": {n: res.config.get("wall_s") for n, res in
                                                           wc.results.items()},
        "load_average": list(os.getloadavg()),
    }
    atomic_write(path, json.dumps(data, indent=1), mkdir=True)
    return data


def _print_cell(d: dict[str, Any]) -> None:
    per = {n: f"{np.mean(np.asarray(r) >= d['failure_return']):.1f}" for n, r in d["returns"].items()}
    print(f"{d['env']} {_agent_key(d['agent'])} B={_fmt(d['budget'])}: success {d['survived']}/{d['episodes']} "
          f"floored {d['floored_mean']:.3f} worst mean {d['worst_mean']:.1f} (per attack success {per}; "
          f"{d['cpu_s']} CPU-s)", flush=True)


def measured(env: str) -> dict[str, dict[str, Any]]:
    """agent -> budget -> cached cell summary."""
    out: dict[str, dict[str, Any]] = {}
    for f in sorted(glob.glob(str(OUT / "cells" / env / "*" / "B*.json"))):
        d = json.loads(Path(f).read_text())
        out.setdefault(_agent_key(d["agent"]), {})[_fmt(d["budget"])] = {
            k: d[k] for k in ("budget", "episodes", "attacks_run", "survived", "success_rate", "floored_mean",
                              "worst_mean", "cpu_s", "wall_s")} | {"file": str(Path(f).relative_to(ROOT))}
    for a in out:
        out[a] = dict(sorted(out[a].items(), key=lambda kv: kv[1]["budget"]))
    return out


def bisect(env: str, agent: str, lo: float, hi: float, *, rel_tol: float, attacks, episodes: int) -> None:
    """The budget where ``agent`` fails on every measured seed, bracketed in (lo, hi]."""
    def every_seed_fails(b: float) -> bool:
        d = measure_cell(env, agent, round(b, 4), attacks=attacks, episodes=episodes)
        _print_cell(d)
        return d["survived"] == 0

    lo_, hi_, calls = bisect_breaking_budget(every_seed_fails, lo, hi, rel_tol=rel_tol, max_budget=8 * lo,
                                             max_calls=6)
    print(f"{env} {agent}: every seed fails in ({lo_:g}, {hi_:g}] ({calls} oracle calls)")


# -- report -------------------------------------------------------------------------------------------------
def suite_check(entries: dict[str, Any], key: str = "calibration_suite_success_rate") -> dict[str, Any]:
    """Where a sub-suite's success rate (``key``) differs from the full suite's, on the full committed entries."""
    cells, differ = 0, []
    for name, c in entries.items():
        if c["quick"] or key not in c:
            continue
        for b, full, cheap in zip(c["budgets"], c["success_rate"], c[key]):
            cells += 1
            if cheap != full:
                differ.append({"agent": name, "budget": b, "full": full, "sub_suite": cheap})
    return {"cells": cells, "differ": differ}


def report(envs) -> None:
    from robust_rl.attacks.threat import load_threat

    grid = load_threat(str(THREAT_FILE)).budgets
    for env in envs:
        entries = committed(env)
        data = {"env": env, "threat": str(THREAT_FILE.relative_to(ROOT)), "failure_return": failure_return(env),
                "shipped_grid": [float(b) for b in grid.get(env, [])], "proposed_grid": PROPOSED[env],
                "calibration_suite": list(CALIBRATION_SUITE), "calibration_suite_check": suite_check(entries),
                "cheap_suite": list(CHEAP_SUITE), "cheap_suite_check": suite_check(entries, "cheap_suite_success_rate"),
                "committed": entries, "measured": measured(env),
                "how": "results/grid-calibration/README.md"}
        atomic_write(OUT / f"{env}.json", json.dumps(data, indent=1), mkdir=True)
        print(f"wrote {OUT / f'{env}.json'}")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("committed")
    c.add_argument("--env", nargs="*", default=list(ENVS))
    m = sub.add_parser("measure")
    m.add_argument("--env", required=True)
    m.add_argument("--budgets", type=float, nargs="+", required=True)
    m.add_argument("--agent")
    m.add_argument("--attacks", default=",".join(CALIBRATION_SUITE))
    m.add_argument("--episodes", type=int, default=10)
    m.add_argument("--force", action="store_true")
    b = sub.add_parser("bisect")
    b.add_argument("--env", required=True)
    b.add_argument("--agent")
    b.add_argument("--lo", type=float, required=True)
    b.add_argument("--hi", type=float, required=True)
    b.add_argument("--rel-tol", type=float, default=0.25)
    b.add_argument("--attacks", default=",".join(CALIBRATION_SUITE))
    b.add_argument("--episodes", type=int, default=10)
    r = sub.add_parser("report")
    r.add_argument("--env", nargs="*", default=list(ENVS))
    args = ap.parse_args(argv)
    if args.cmd == "committed":
        print_committed(args.env)
    elif args.cmd == "measure":
        agent = args.agent or f"zoo:ppo-{args.env}"
        for B in args.budgets:
            _print_cell(measure_cell(args.env, agent, B, attacks=tuple(args.attacks.split(",")),
                                     episodes=args.episodes, force=args.force))
    elif args.cmd == "bisect":
        bisect(args.env, args.agent or f"zoo:ppo-{args.env}", args.lo, args.hi, rel_tol=args.rel_tol,
               attacks=tuple(args.attacks.split(",")), episodes=args.episodes)
    else:
        report(args.env)


if __name__ == "__main__":
    main()
