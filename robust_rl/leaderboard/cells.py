"""One leaderboard cell (adversary, clean, budget or effort): its run in the sandboxed child, and its cost.

A kind track's cells (``threat_kind`` set) train the ā adversary and build the takeover suite through
``robust_rl.leaderboard.kind_track``; the rest of each cell (the cascade, the records) is the same."""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from robust_rl.errors import UserError
from robust_rl.io import atomic_write
from robust_rl.leaderboard import protocol as P

__all__ = ["SANDBOX_LIMITS", "cell_episodes", "check_cell_seeds", "cost_block", "episode_bar", "progress_to",
           "run_protocol_cell"]

#: Limits of each cell's child process (memory in MiB, CPU seconds, largest file in MiB).
SANDBOX_LIMITS = {"memory_mb": 8192, "cpu_s": 3 * 3600, "fsize_mb": 64}
_LISTENER: Callable[[int, int], None] | None = None  # run_protocol_cell's progress when none is passed


# -- what runs in the sandboxed child ------------------------------------------------------------------------
def _cell_body(cell: dict[str, Any]) -> dict[str, Any]:
    """One cell, in the limited child: load the submission safely and evaluate. Returns plain JSON data.

    Reports its progress in episodes (``cell_episodes``) to the parent as it goes (``report_progress``). A cell
    with ``prev_action`` loads a memory agent: every env it runs on appends the previous executed action."""
    from robust_rl.security.safe_load import load_untrusted
    from robust_rl.security.sandbox import report_progress

    victim = load_untrusted(cell["model"], env_id=cell["env_id"], algo=cell["algo"], obs_norm=cell["obs_norm"],
                            name=cell["name"], prev_action=bool(cell.get("prev_action", False)))
    if not P.plan_reads_critic(cell.get("protocol_version", P.PROTOCOL_VERSION)):  # 4+: actions only
        getattr(victim, "unit_scale_surrogate", lambda: None)()
    for key in ("model_sha256", "obs_norm_sha256"):  # the cell is cached under these: it must run on that content
        if key in cell and getattr(victim, key) != cell[key]:
            raise UserError(f"{key[:-7].replace('_', ' ')} file changed during the submit (sha256 "
                            f"{str(getattr(victim, key))[:12]}..., planned {str(cell[key])[:12]}...); leave the "
                            "submitted files alone while it runs, then rerun")
    from robust_rl.envs.remote import adopt_orphans, env_server_cpu

    adopt_orphans()  # env servers orphaned by their parent come back to this process, to be counted
    t0, c0, e0 = time.perf_counter(), time.process_time(), _children_cpu()
    if cell["kind"] == "adversary" and cell.get("threat_kind"):  # a kind track's ā adversary
        from robust_rl.leaderboard.kind_track import train_cell

        out = train_cell(victim, cell)
        return {"adversary": str(out), "wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0,
                "env_server_cpu_s": env_server_cpu() - e0}
    if cell["kind"] == "adversary":
        from robust_rl.train.adversary import train_adversary

        how = P.adversary_settings(cell.get("protocol_version", P.PROTOCOL_VERSION))
        out = train_adversary(victim, cell["env_id"], budgets=cell["budgets"], horizon=cell["horizon"],
                              spatial=cell["spatial"], temporal=cell["temporal"], timesteps=cell["timesteps"],
                              seed=cell["seed"], out=cell["adversary"], victim_sha256=victim.model_sha256,
                              victim_name=cell["name"], init=how["init"], select_episodes=how["select_episodes"],
                              select_per_budget=how["select_per_budget"])
        return {"adversary": str(out), "wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0,
                "env_server_cpu_s": env_server_cpu() - e0}
    if cell["kind"] == "clean":
        from robust_rl.eval.evaluate import evaluate

        res = evaluate(victim, cell["env_id"], None, episodes=cell["episodes"], seed=cell["seed"], deterministic=True,
                       progress=report_progress)
        return {"seeds": [r["seed"] for r in res.records], "returns": [float(r["return"]) for r in res.records],
                "wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0,
                "env_server_cpu_s": env_server_cpu() - e0}
    from robust_rl.eval.suite import build_suite
    from robust_rl.eval.worst_case import evaluate_worst_case

    if cell.get("threat_kind"):  # a kind track: its takeover suite (robust_rl.leaderboard.kind_track)
        from robust_rl.leaderboard.kind_track import suite_cell

        attacks = suite_cell(victim, cell)
    else:
        attacks = build_suite(cell["threat"], cell["env_id"], cell["budget"], victim=victim,
                              adversary=cell["adversary"], seed=cell["seed"], quick=cell["quick"],
                              attacks=tuple(cell["attacks"]), effort=int(cell.get("factor", 1)),
                              **P.plan_bootstrap(cell.get("protocol_version", P.PROTOCOL_VERSION), cell["env_id"]))
    t_suite, c_suite = time.perf_counter() - t0, time.process_time() - c0
    n = int(cell["episodes"])

    def attack_done(_name: str, k: int, of: int) -> None:  # each attack runs on every seed (or skips it): n episodes
        report_progress(k * n, of * n)
    if "cascade_below" not in cell:  # protocol <= 3: every attack on every seed, one batched run each
        wc = evaluate_worst_case(victim, cell["env_id"], attacks, episodes=cell["episodes"], seed=cell["seed"],
                                 deterministic=True, progress=attack_done)
        per_seed = {n: [float(r["return"]) for r in res.records] for n, res in wc.results.items()}
        cascade = {}
    else:  # protocol 4+: the cascade, in the cell's order (CASCADE_ORDER), on independent episodes
        attacks = {n: attacks[n] for n in cell["attacks"] if n in attacks}
        wc = evaluate_worst_case(victim, cell["env_id"], attacks, episodes=cell["episodes"], seed=cell["seed"],
                                 deterministic=True, independent=True, cascade_below=float(cell["cascade_below"]),
                                 progress=attack_done)
        per_seed = {n: [rec["returns"][n] for rec in wc.records] for n in wc.names}  # None: skipped
        cascade = {"cascade": wc.cascade()}
    return {"seeds": list(wc.seeds), "attacks": per_seed, **cascade,
            "configs": {n: res.config.get("attack", {}) for n, res in wc.results.items()},
            "suite_wall_s": t_suite, "attack_wall_s": {n: res.config.get("wall_s") for n, res in wc.results.items()},
            "suite_cpu_s": c_suite, "cpu_s": time.process_time() - c0, "wall_s": time.perf_counter() - t0,
            "env_server_cpu_s": env_server_cpu() - e0}


def _children_cpu() -> float:
    """CPU seconds (user + system) of this process's waited-for children so far (the baseline of
    ``env_server_cpu``)."""
    import resource

    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return float(ru.ru_utime + ru.ru_stime)


def cell_episodes(cell: dict[str, Any]) -> int:
    """The episodes a cell runs, the unit of its progress: the clean seeds, each attack on each attack seed (a
    cascade's skipped seeds count as run), none for the adversary's training."""
    if cell["kind"] == "clean":
        return int(cell["episodes"])
    if cell["kind"] in ("budget", "effort"):
        return int(cell["episodes"]) * len(cell["attacks"])
    return 0


def run_protocol_cell(cell: dict[str, Any], out_dir: str,
                      progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """Run ``cell`` in the limited child and write ``<out_dir>/cells/<id>.json`` (the sweep backends call this).

    ``progress``: called ``progress(episodes_done, episodes)`` here as the child reports them (increasing);
    default: the one ``progress_to`` set, else, in a sweep's pool worker, the parent's episode bar
    (``robust_rl.eval.sweep.worker_progress``)."""
    from robust_rl.eval.sweep import worker_progress
    from robust_rl.security.sandbox import run_limited

    if progress is None:
        progress = _LISTENER if _LISTENER is not None else worker_progress()
    t0 = time.perf_counter()
    result = run_limited(_cell_body, cell, progress=progress, **SANDBOX_LIMITS)
    data = {"config": cell, "result": result, "wall_s": time.perf_counter() - t0}
    atomic_write(Path(out_dir) / "cells" / f"{cell['cell']}.json", json.dumps(data, default=float), mkdir=True)
    return {"cell": cell["cell"], "wall_s": data["wall_s"]}


@contextmanager
def progress_to(callback: Callable[[int, int], None] | None) -> Iterator[None]:
    """Within the block, ``run_protocol_cell`` reports to ``callback`` when it is given no ``progress``."""
    global _LISTENER
    old, _LISTENER = _LISTENER, callback
    try:
        yield
    finally:
        _LISTENER = old


def episode_bar(bars) -> Callable[[int, int], None] | None:
    """A ``progress(done, total)`` callback for one cell that advances the episode bar of ``bars``
    (``robust_rl.eval.sweep.ProgressBars``) by what is new; None when the bars are off."""
    from robust_rl.eval.sweep import increments_to

    return increments_to(bars.live_queue())


# -- the parent: what a finished cell holds ------------------------------------------------------------------
def check_cell_seeds(results: list[dict[str, Any]], expected: list[list[int]]) -> None:
    """Refuse finished cells (their ``result`` blocks) whose seeds are not the protocol's, in order."""
    for result, want in zip(results, expected, strict=True):
        if list(result["seeds"]) != want:
            raise UserError(f"cell seeds {result['seeds'][:3]}... differ from the protocol's {want[:3]}...")


def cost_block(done: dict[str, Any], t0: float, backend: str, workers: int) -> dict[str, Any]:
    """The entry's ``cost`` block: per cell, wall seconds and CPU seconds, the latter with the env servers' CPU
    added where the cell reports it (``env_server_cpu_s``: the CPU of the children the cell's process reaped)."""
    wall = {k: round(v["wall_s"], 1) for k, v in done.items()}
    env = {}
    for k, v in done.items():
        x = v["result"].get("env_server_cpu_s")
        env[k] = float(x) if isinstance(x, int | float) and not isinstance(x, bool) else None
    cpu = {k: round(float(v["result"].get("cpu_s", 0.0)) + (env[k] or 0.0), 1) for k, v in done.items()}
    return {"cell_wall_s": wall, "cell_cpu_s": cpu, "cpu_s": round(sum(cpu.values()), 1),
            "cell_env_server_cpu_s": {k: None if x is None else round(x, 1) for k, x in env.items()},
            "env_servers_included": all(x is not None for x in env.values()),
            "submit_wall_s": round(time.perf_counter() - t0, 1), "backend": backend, "workers": workers}
