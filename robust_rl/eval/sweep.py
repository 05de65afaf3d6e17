"""``sweep()``: run every cell of a grid, resumably, in local worker processes (or on Ray).

Layout of the output folder::

    DIR/sweep.json        the grid, its expanded cells, versions, the command line
    DIR/cells/<id>.json   one finished cell: its config, per-episode records, traces (written atomically)
    DIR/results.csv       tidy table, one row per episode (also results.jsonl); rebuilt from cells/ at the end
    DIR/traces.csv        per-step δ for the cells the grid traces

A grid over a threat of another kind (``threat: pr-mdp``, ...: ``robust_rl.eval.grid``) runs each cell's
attack as ``robust_rl.eval.kind_search.build_kind_attack`` builds it from the cell's ``threat_spec``; a
universal attack is fitted inside its cell with the cell's ``deterministic`` and, unless the threat's suite
sets ``fit_max_steps``, its ``max_steps``. Its rows carry the ``threat``, ``kind`` and ``fault`` columns too.

A cell is skipped when its file exists with the same configuration, so rerunning the same command after a
kill resumes where it stopped and recomputes nothing. Within a worker, loaded agents are cached and a cell's
episodes run as one vectorised batch.
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from robust_rl.attacks.registry import ATTACK_NAMES, is_windowed
from robust_rl.errors import UserError, short
from robust_rl.eval.grid import Grid, expand, load_grid
from robust_rl.io import atomic_path, atomic_write
from robust_rl.process import die_with_parent

__all__ = ["WINDOWED_ATTACKS", "ProgressBars", "cell_finished", "increments_to", "run_cell", "run_pool", "run_ray",
           "sweep", "worker_progress", "write_results"]

_VICTIMS: dict[tuple, Any] = {}
_QUEUE = None


def _victim(cell):
    from robust_rl.agents import load_agent

    key = (cell["agent_path"], cell["algo"])
    if key not in _VICTIMS:
        _VICTIMS[key] = load_agent(cell["agent_path"], cell["algo"])
    return _VICTIMS[key]


WINDOWED_ATTACKS = tuple(name for name in ATTACK_NAMES if is_windowed(name))
"""Attacks whose cell budget is the window budget B over H steps (the registry's); the others get the cell's b."""


def cell_attack(cell):
    """The attack a sweep cell runs (None for "none"), built as the cell records it."""
    from robust_rl.attacks import make_attack

    if cell["attack"] == "none":
        return None
    if cell.get("kind"):  # a threat of another kind: its suite's attack, rebuilt from the cell's own threat spec
        from robust_rl.attacks.kinds import parse_kind_threat
        from robust_rl.eval.kind_search import build_kind_attack

        threat = parse_kind_threat(cell["threat_spec"], source=f"sweep cell {cell['cell']}")
        fit = {}
        if cell["attack"] == "universal":  # fitted the way the cell evaluates: its actions, its episode cap
            fit["deterministic"] = cell["deterministic"]
            if cell["max_steps"] is not None and "fit_max_steps" not in threat.suite.get("universal", {}):
                fit["fit_max_steps"] = cell["max_steps"]
        return build_kind_attack(threat, cell["attack"], budget=cell["budget"], env_id=cell["env_id"],
                                 victim=_victim(cell), fault=cell["fault"] or None, seed=cell["seed"],
                                 eval_seed=cell["seed"], **fit)
    opts = dict(cell["options"])
    common = {"seed": cell["seed"], "relative": cell["relative"], **opts}
    if is_windowed(cell["attack"]):  # the window budget B over H steps, not the per-step b
        return make_attack(cell["attack"], budget=cell["budget"], horizon=cell["horizon"], spatial=cell["spatial"],
                           temporal=cell["temporal"], **common)
    return make_attack(cell["attack"], budget=cell["step_budget"], spatial=cell["spatial"], **common)


def run_cell(cell: dict[str, Any], out_dir: str) -> dict[str, Any]:
    """Evaluate one cell and write ``cells/<id>.json``. Runs in a worker process (or in-process)."""
    import torch

    from robust_rl.eval.evaluate import evaluate

    torch.set_num_threads(1)
    progress = worker_progress()
    t0 = time.perf_counter()
    result = evaluate(_victim(cell), cell["env_id"], cell_attack(cell), episodes=cell["episodes"], seed=cell["seed"],
                      deterministic=cell["deterministic"], n_envs=cell["n_envs"], max_steps=cell["max_steps"],
                      trace=cell["trace"], progress=progress or False, agent_name=cell["agent"])
    data = {"config": cell, "records": result.records, "traces": result.traces, "eval_config": result.config,
            "wall_s": time.perf_counter() - t0}
    atomic_write(Path(out_dir) / "cells" / f"{cell['cell']}.json", json.dumps(data, default=float))
    return {"cell": cell["cell"], "wall_s": data["wall_s"], "mean_return": result.mean_return}


def increments_to(queue) -> Callable[[int, int], None] | None:
    """A ``progress(done, total)`` callback for one cell whose ``done`` only grows: it puts what is new since its
    last call (``done`` minus the largest ``done`` seen) on ``queue``, the unit ``ProgressBars`` counts; None for
    no queue."""
    if queue is None:
        return None
    seen = [0]

    def advance(done: int, _total: int) -> None:
        if done > seen[0]:
            queue.put(done - seen[0])
            seen[0] = done

    return advance


def worker_progress() -> Callable[[int, int], None] | None:
    """Inside a cell that ``sweep`` or ``run_pool`` runs (a pool worker, or in-process): a ``progress(done,
    total)`` callback, in episodes, that advances the parent's episode bar (``increments_to`` its progress queue).
    None where nobody listens: the bars off, outside a sweep. Call it once per cell."""
    return increments_to(_QUEUE)


def _init_worker(queue, parent: int | None = None) -> None:
    global _QUEUE
    _QUEUE = queue
    die_with_parent(parent)


def cell_finished(out: Path, cell: dict[str, Any]) -> bool:
    """Whether ``out/cells/<id>.json`` holds a result of exactly ``cell`` (the same configuration); a torn file
    or one of another configuration is not, and its cell is run again."""
    path = out / "cells" / f"{cell['cell']}.json"
    if not path.is_file():
        return False
    try:
        return json.loads(path.read_text())["config"] == json.loads(json.dumps(cell, default=float))
    except (json.JSONDecodeError, KeyError, OSError):
        return False  # a torn or foreign file: recompute


def sweep(grid: str | Path | Grid, out: str | Path, *, workers: int = 1, backend: str = "local",
          progress: bool = True, ray_address: str | None = None) -> Path:
    """Run ``grid`` into ``out`` (resuming finished cells) and write the tidy results. Returns ``out``.

    backend: ``"local"`` (a process pool of ``workers``) or ``"ray"`` (a Ray cluster: the one at ``ray_address``
    or ``RAY_ADDRESS``, else a local one with ``workers`` CPUs, started and stopped here)."""
    if backend not in ("local", "ray"):
        raise UserError(f"unknown backend {backend!r}; use 'local' or 'ray'")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise UserError(f"workers must be an integer >= 1, got {workers!r}")
    out = Path(out)
    for folder in (out, out / "cells"):
        if folder.exists() and not folder.is_dir():
            raise UserError(f"sweep output {short(str(folder))} is a file, not a folder; pass --out a folder "
                            "(it is created if missing; rerun with the same one to resume)")
    grid = grid if isinstance(grid, Grid) else load_grid(grid)
    (out / "cells").mkdir(parents=True, exist_ok=True)
    cells = expand(grid)
    _write_manifest(out, grid, cells)
    todo = [c for c in cells if not cell_finished(out, c)]
    total_eps = sum(c["episodes"] for c in todo)
    bars = ProgressBars(progress, len(cells), len(cells) - len(todo), total_eps)
    try:
        if not todo:
            pass
        elif backend == "ray":
            run_ray(todo, out, workers, bars, ray_address)
        elif workers == 1:
            global _QUEUE
            _QUEUE = bars.live_queue()
            try:
                for cell in todo:
                    run_cell(cell, str(out))
                    bars.cell_done()
            finally:
                _QUEUE = None
        else:
            run_pool(todo, out, workers, bars)
    finally:
        bars.close()
    write_results(out, cells)
    return out


def run_pool(todo, out, workers, bars, fn=None) -> None:
    """``fn(cell, out_dir)`` (default ``run_cell``) for every cell in a spawn process pool."""
    import concurrent.futures as cf
    import multiprocessing as mp

    ctx = mp.get_context("spawn")  # torch is loaded here; spawn keeps workers clean
    manager = None
    if bars.enabled:  # the progress queue's server process dies with this one too (a parent-death signal)
        from multiprocessing.managers import SyncManager

        manager = SyncManager(ctx=ctx)
        manager.start(die_with_parent, (os.getpid(),))  # robust_rl.process: a light import
    try:
        queue = manager.Queue() if manager is not None else None
        pool = cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker,
                                      initargs=(queue, os.getpid()))
        _pool_run(pool, todo, out, bars, queue, fn)
    finally:
        if manager is not None:
            manager.shutdown()


def _pool_run(pool, todo, out, bars, queue, fn) -> None:
    import concurrent.futures as cf

    try:
        pending = {pool.submit(fn or run_cell, c, str(out)) for c in todo}
        while pending:
            done, pending = cf.wait(pending, timeout=0.25, return_when=cf.FIRST_COMPLETED)
            bars.drain(queue)
            for fut in done:
                fut.result()  # re-raise a worker's error here (finished cells stay saved)
                bars.cell_done()
        bars.drain(queue)
    except BaseException:
        # Ctrl-C, SIGTERM or a failed cell: stop the other workers now rather than wait for their cells
        # (finished cells are on disk; a rerun resumes from them).
        procs = list(getattr(pool, "_processes", {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in procs:
            proc.terminate()
        raise
    pool.shutdown(wait=True)


def _ray_task(fn, cell, out_dir, queue):
    """One Ray task: ``fn(cell, out_dir)`` with ``worker_progress`` reporting to the driver's queue (a Ray queue
    actor), or to nobody when the bars are off."""
    global _QUEUE
    _QUEUE = queue
    try:
        return fn(cell, out_dir)
    finally:
        _QUEUE = None


def run_ray(todo, out, workers, bars, address, fn=None) -> None:
    """``fn(cell, out_dir)`` (default ``run_cell``) for every cell as Ray tasks (the leaderboard reuses this).
    With the bars on, the tasks' episodes advance the episode bar through a Ray queue, drained while waiting."""
    try:
        import ray
    except ImportError:
        raise UserError("the ray backend needs Ray: pip install 'robust-rl[ray]' (or use --backend local)") from None
    started = not ray.is_initialized()
    if started:
        import os as _os

        address = address or _os.environ.get("RAY_ADDRESS")
        kwargs = {"address": address} if address else {"num_cpus": workers, "include_dashboard": False}
        ray.init(ignore_reinit_error=True, log_to_driver=False, **kwargs)
    try:
        queue = None
        if bars.enabled:
            from ray.util.queue import Queue

            queue = Queue()
        remote = ray.remote(num_cpus=1)(_ray_task)
        refs = [remote.remote(fn or run_cell, c, str(out.resolve()), queue) for c in todo]
        while refs:
            done, refs = ray.wait(refs, num_returns=1, timeout=0.5)
            bars.drain(queue)
            for ref in done:
                ray.get(ref)  # re-raises a failed cell's error; finished cells stay saved
                bars.drain(queue)
                bars.cell_done(episodes=True)
    finally:
        if started:
            ray.shutdown()


class ProgressBars:
    """Progress over cells and episodes (tqdm), fed by workers through a queue."""

    def __init__(self, enabled: bool, n_cells: int, already: int, episodes: int):
        self.enabled = bool(enabled)
        self.queue = None
        self.episodes_left = episodes
        if not self.enabled:
            return
        import queue as q

        from tqdm.auto import tqdm

        self.queue = q.SimpleQueue()
        self.cells = tqdm(total=n_cells, initial=already, desc="cells", unit="cell", position=0)
        self.eps = tqdm(total=episodes, desc="episodes", unit="ep", position=1, leave=False)

    def live_queue(self):
        """For in-process runs: a queue-like object whose put() advances the episode bar at once."""
        if not self.enabled:
            return None
        bar = self.eps

        class _Live:
            def put(self, n):
                bar.update(n)

        return _Live()

    def drain(self, queue=None) -> None:
        queue = queue or self.queue
        if not self.enabled or queue is None:
            return
        n = 0
        while True:
            try:
                n += queue.get_nowait()
            except Exception:
                break
        if n:
            self.eps.update(n)

    def cell_done(self, episodes: bool = False) -> None:
        if self.enabled:
            self.drain()
            self.cells.update(1)

    def close(self) -> None:
        if self.enabled:
            self.cells.close()
            self.eps.close()


def _write_manifest(out: Path, grid: Grid, cells: list[dict]) -> None:
    import gymnasium
    import stable_baselines3
    import torch

    import robust_rl
    from robust_rl._portable import portable_command

    manifest = {"name": grid.name, "grid": grid.to_dict(), "cells": cells, "episodes": grid.episodes,
                "seed": grid.seed, "deterministic": grid.deterministic,
                "budget_units": "relative" if grid.relative else "absolute",
                "code": robust_rl.code_version(),
                "versions": {"robust_rl": robust_rl.__version__, "stable_baselines3": stable_baselines3.__version__,
                             "gymnasium": gymnasium.__version__, "torch": torch.__version__},
                "command": portable_command([Path(sys.argv[0]).name, *sys.argv[1:]])}
    atomic_write(out / "sweep.json", json.dumps(manifest, default=float))


KEY_COLUMNS = ["agent", "env_id", "attack", "spatial", "temporal", "budget", "horizon", "step_budget",
               "budget_units", "deterministic", "cell"]
#: Columns of the cells of a threat of another kind (``budget`` is then its grid value: α, ε, a severity).
KIND_COLUMNS = ["threat", "kind", "fault"]


def write_results(out: str | Path, cells: list[dict] | None = None) -> Path:
    """(Re)build results.csv / results.jsonl / traces.csv from the finished cell files."""
    import pandas as pd

    out = Path(out)
    if cells is None:
        cells = json.loads((out / "sweep.json").read_text())["cells"]
    rows, traces = [], []
    for cell in cells:
        path = out / "cells" / f"{cell['cell']}.json"
        if not path.is_file():
            continue
        data = json.loads(path.read_text())
        keys = {k: cell[k] for k in KEY_COLUMNS}
        keys.update({k: cell[k] for k in KIND_COLUMNS if k in cell})
        for r in data["records"]:
            row = {**keys, **{k: v for k, v in r.items() if k != "mass"}}
            row.update({f"mass_{i}": m for i, m in enumerate(r["mass"])})
            rows.append(row)
        for t in data.get("traces", []):
            delta = t["delta"]
            trow = {k: keys[k] for k in ("cell", "agent", "env_id", "attack", "spatial", "temporal", "budget",
                                         "horizon")}
            trow.update({"episode": t["episode"], "t": t["t"], "reward": t["reward"],
                         "delta_l1": sum(abs(x) for x in delta), "delta_l2": sum(x * x for x in delta) ** 0.5,
                         "delta_linf": max((abs(x) for x in delta), default=0.0)})
            trow.update({f"delta_{i}": x for i, x in enumerate(delta)})
            traces.append(trow)
    frame = pd.DataFrame(rows)
    for name, df in (("results.csv", frame), ("traces.csv", pd.DataFrame(traces))):
        with atomic_path(out / name) as tmp:
            df.to_csv(tmp, index=False)
    with atomic_path(out / "results.jsonl") as tmp:
        frame.to_json(tmp, orient="records", lines=True)
    return out / "results.csv"
