"""The grid check (robust_rl.leaderboard.grid_check), with known answers: entries whose success rates are set by
construction (Hopper's failure return is 1000: a seed at 3000 survives, one at 500 fails)."""

from __future__ import annotations

from entry_fixtures import protocol_entry

from robust_rl.cli import main
from robust_rl.leaderboard import protocol as P
from robust_rl.leaderboard.grid_check import grid_separation, separation_notes

ENV = "Hopper-v5"
GRID = (0.05, 0.1, 0.25, 0.5)
TRACK = f"{ENV}__action-l2l2-h5"


def _entry(name: str, survivors: list[int], *, quick: bool = False) -> dict:
    """An entry whose first ``survivors[k]`` attack seeds survive budget ``GRID[k]`` (non-increasing) and the
    rest fail."""
    seeds = P.protocol_seeds(quick=quick)
    n = len(seeds["attack"])
    cells = [{"budget": b, "attacks": {"mas": [3000.0 if i < s else 500.0 for i in range(n)],
                                       "las": [3100.0 if i < s else 600.0 for i in range(n)]}}
             for b, s in zip(GRID, survivors)]
    return protocol_entry(name, env_id=ENV, quick=quick, cells=cells, clean_returns=[3500.0] * len(seeds["clean"]))


def test_rates_come_from_the_entries_and_a_budget_separates_only_where_they_differ() -> None:
    a = _entry("a", [20, 20, 10, 0])  # success 1, 1, 0.5, 0
    b = _entry("b", [20, 14, 0, 0])   # success 1, 0.7, 0, 0
    assert a["survival"]["success_rate"] == [1.0, 1.0, 0.5, 0.0]
    rows = grid_separation([a, b])
    assert [(r["budget"], r["lowest"], r["highest"], r["separates"]) for r in rows] == [
        (0.05, 1.0, 1.0, False), (0.1, 0.7, 1.0, True), (0.25, 0.0, 0.5, True), (0.5, 0.0, 0.0, False)]
    assert rows[1]["at_lowest"] == ["b"] and rows[1]["at_highest"] == ["a"] and rows[0]["at_highest"] == ["a", "b"]
    assert separation_notes(rows, TRACK) == [
        "B=0.05 (protocol 4) separates no agents: all 2 at 100% success",
        "B=0.5 (protocol 4) separates no agents: all 2 at 0% success"]
    assert separation_notes(rows, "Walker2d-v5__action-l2l2-h5") == []


def test_quick_entries_and_entries_without_success_rates_are_left_out() -> None:
    a = _entry("a", [20, 20, 10, 0])
    quick = _entry("q", [3, 0, 0, 0], quick=True)
    old = {**_entry("old", [20, 0, 0, 0]), "protocol_version": "3"}
    del old["survival"]
    rows = grid_separation([a, quick, old])
    assert {r["agents"] for r in rows} == {1} and all(not r["separates"] for r in rows)
    assert separation_notes(rows, TRACK) == ["protocol 4 has one agent: no budget can separate agents yet"]


def test_list_prints_the_budgets_that_separate_nothing(tmp_path, capsys) -> None:
    from robust_rl.leaderboard.entry import write_entry

    for e in (_entry("a", [20, 20, 10, 0]), _entry("b", [20, 14, 0, 0])):
        write_entry(e, tmp_path)
    assert main(["leaderboard", "list", "--root", str(tmp_path)]) == 0
    lines = [ln.strip() for ln in capsys.readouterr().out.splitlines() if ln.strip().startswith("grid:")]
    assert lines == ["grid: B=0.05 (protocol 4) separates no agents: all 2 at 100% success",
                     "grid: B=0.5 (protocol 4) separates no agents: all 2 at 0% success"]
