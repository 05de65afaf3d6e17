"""Progress from a process pool or Ray: cells run by ``run_pool`` workers or Ray tasks advance the parent's
episode bar through ``robust_rl.eval.sweep.worker_progress``, for sweep cells and for sandboxed leaderboard cells
alike; the bar's final count is the number of episodes run."""

from __future__ import annotations

from pathlib import Path

import pytest

from robust_rl.eval.sweep import ProgressBars, increments_to, run_pool, run_ray, worker_progress
from robust_rl.leaderboard.cells import cell_episodes, run_protocol_cell

ZOO_LLC = Path(__file__).resolve().parents[1] / "robust_rl" / "agents" / "zoo" / "ppo-LunarLanderContinuous-v3"


def counting_cell(cell: dict, out_dir: str) -> dict:
    """Runs in a pool worker: report episodes 1..n of the cell, as ``evaluate`` does, with one repeat."""
    progress = worker_progress()
    n = cell["episodes"]
    for k in (*range(1, n + 1), n):  # a repeated report adds nothing
        progress(k, n)
    return {"cell": cell["cell"]}


def _bars(total: int) -> ProgressBars:
    return ProgressBars(True, 3, 0, total)


def test_pool_workers_advance_the_episode_bar_to_the_episodes_run(tmp_path) -> None:
    todo = [{"cell": f"c{i}", "episodes": n} for i, n in enumerate((2, 3, 4))]
    bars = _bars(9)
    try:
        run_pool(todo, tmp_path, 2, bars, fn=counting_cell)
        assert bars.eps.n == 9 and bars.cells.n == 3
    finally:
        bars.close()


def test_ray_tasks_advance_the_episode_bar_to_the_episodes_run(tmp_path) -> None:
    pytest.importorskip("ray")
    import sys

    from ray import cloudpickle

    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # Ray's workers cannot import a test module
    todo = [{"cell": f"c{i}", "episodes": n} for i, n in enumerate((2, 3, 4))]
    bars = _bars(9)
    try:
        run_ray(todo, tmp_path, 2, bars, None, fn=counting_cell)
        assert bars.eps.n == 9 and bars.cells.n == 3
    finally:
        bars.close()
    assert worker_progress() is None  # the driver's own global is untouched


def test_sandboxed_leaderboard_cells_in_a_pool_advance_the_bar(tmp_path) -> None:
    """Two clean cells (1 and 2 episodes of the zoo lander) in two workers: the bar ends at 3."""
    todo = [{"cell": f"clean{n}", "kind": "clean", "model": str(ZOO_LLC / "model.zip"),
             "env_id": "LunarLanderContinuous-v3", "algo": "ppo", "name": "t", "obs_norm": None, "quick": True,
             "protocol_version": "1", "episodes": n, "seed": 0} for n in (1, 2)]
    total = sum(cell_episodes(c) for c in todo)
    bars = ProgressBars(True, len(todo), 0, total)
    try:
        run_pool(todo, tmp_path, 2, bars, fn=run_protocol_cell)
        assert total == 3 and bars.eps.n == 3
    finally:
        bars.close()
    assert all((tmp_path / "cells" / f"{c['cell']}.json").is_file() for c in todo)


def test_no_listener_outside_a_sweep_and_increments_only_grow() -> None:
    assert worker_progress() is None and increments_to(None) is None
    got: list = []

    class Queue:
        def put(self, n: int) -> None:
            got.append(n)

    advance = increments_to(Queue())
    for done in (1, 1, 4, 2, 5):
        advance(done, 5)
    assert got == [1, 3, 1] and sum(got) == 5
