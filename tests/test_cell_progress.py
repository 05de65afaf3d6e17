"""Progress from a sandboxed child: report_progress crosses the result pipe, and a leaderboard cell reports the
episodes it has run, so the submitting process's episode bar moves while the child works."""

from __future__ import annotations

from pathlib import Path

import pytest

from robust_rl.leaderboard.cells import cell_episodes, episode_bar, run_protocol_cell
from robust_rl.security.sandbox import SandboxError, report_progress, run_limited

ZOO_LLC = Path(__file__).resolve().parents[1] / "robust_rl" / "agents" / "zoo" / "ppo-LunarLanderContinuous-v3"


def count_to(n: int) -> str:
    """Runs in the child: report 1..n of n, then return."""
    for k in range(1, n + 1):
        report_progress(k, n)
    return "done"


def count_then_fail(n: int) -> None:
    for k in range(1, n + 1):
        report_progress(k, n)
    raise ValueError("a bug after two reports")


def test_reports_reach_the_parent_in_order_before_the_result() -> None:
    seen: list = []
    assert run_limited(count_to, 4, progress=lambda done, total: seen.append((done, total))) == "done"
    assert seen == [(1, 4), (2, 4), (3, 4), (4, 4)]
    assert run_limited(count_to, 4) == "done"  # nobody listening: the reports are not sent
    assert report_progress(1, 2) is None  # outside a sandbox: nothing


def test_a_failing_child_still_fails_after_its_reports() -> None:
    seen: list = []
    with pytest.raises((SandboxError, RuntimeError)):
        run_limited(count_then_fail, 2, progress=lambda done, total: seen.append(done))
    assert seen == [1, 2]


def test_a_clean_cell_reports_each_episode_up_to_the_cell_size(tmp_path) -> None:
    cell = {"cell": "clean", "kind": "clean", "model": str(ZOO_LLC / "model.zip"), "env_id": "LunarLanderContinuous-v3",
            "algo": "ppo", "name": "t", "obs_norm": None, "quick": True, "protocol_version": "1", "episodes": 3,
            "seed": 0}
    seen: list = []
    run_protocol_cell(cell, str(tmp_path), progress=lambda done, total: seen.append((done, total)))
    assert seen == [(1, 3), (2, 3), (3, 3)]  # increasing, ending at the cell's episodes
    assert cell_episodes(cell) == 3
    assert (tmp_path / "cells" / "clean.json").is_file()


def test_episode_sizes_of_the_cells() -> None:
    assert cell_episodes({"kind": "budget", "episodes": 5, "attacks": ["random", "learned", "mas"]}) == 15
    assert cell_episodes({"kind": "effort", "episodes": 2, "attacks": ["random"]}) == 2
    assert cell_episodes({"kind": "adversary"}) == 0


def test_episode_bar_advances_by_what_is_new() -> None:
    class Bars:
        def __init__(self) -> None:
            self.puts: list = []

        def live_queue(self):
            bars = self

            class Live:
                def put(self, n):
                    bars.puts.append(n)

            return Live()

    bars = Bars()
    advance = episode_bar(bars)
    for done in (1, 3, 3, 5):
        advance(done, 5)
    assert bars.puts == [1, 2, 2] and sum(bars.puts) == 5

    class Off:
        def live_queue(self):
            return None

    assert episode_bar(Off()) is None


def test_progress_to_is_the_default_listener_inside_its_block(tmp_path, monkeypatch) -> None:
    import robust_rl.security.sandbox as sandbox
    from robust_rl.leaderboard.cells import progress_to

    got: list = []

    def fake_run_limited(fn, cell, progress=None, **limits):
        progress(1, 1)
        return {"seeds": [0]}

    monkeypatch.setattr(sandbox, "run_limited", fake_run_limited)
    cell = {"cell": "c", "kind": "clean", "episodes": 1}
    with progress_to(lambda done, total: got.append(done)):
        run_protocol_cell(cell, str(tmp_path))
    assert got == [1]
    with pytest.raises(TypeError):  # outside the block nobody listens: the fake's progress is None
        run_protocol_cell(cell, str(tmp_path))
