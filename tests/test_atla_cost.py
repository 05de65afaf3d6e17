"""benchmarks/atla_cost.py: the process-tree CPU count (forks that RUSAGE_CHILDREN never sees) and the ratios.

The tree count is checked on /proc snapshots handed to it, so no test depends on when a sampler runs."""

from __future__ import annotations

import importlib.util
import os
import resource
import subprocess
import sys
from pathlib import Path

import pytest

spec = importlib.util.spec_from_file_location("atla_cost", Path(__file__).parents[1] / "benchmarks" / "atla_cost.py")
atla_cost = importlib.util.module_from_spec(spec)
spec.loader.exec_module(atla_cost)

class _FakeProc:
    """``_proc_table`` snapshots to hand out one per ``TreeCpu.sample``: pid -> (ppid, start ticks, own CPU s)."""

    def __init__(self, *tables):
        self.tables = list(tables)

    def __call__(self):
        return self.tables.pop(0)


def test_tree_cpu_keeps_the_last_cpu_of_every_descendant(monkeypatch):
    """Counted from /proc snapshots, no clock: a grandchild that exits between samples keeps its last value,
    a reused pid (another start time) is another process, and processes outside the tree are not counted."""
    me = os.getpid()
    fake = _FakeProc(
        {me: (1, 1, 9.0), 100: (me, 10, 0.2), 101: (100, 20, 0.1), 7: (1, 5, 50.0)},
        {me: (1, 1, 9.5), 100: (me, 10, 0.5), 101: (100, 20, 0.4), 7: (1, 5, 60.0)},
        {me: (1, 1, 9.9), 100: (me, 10, 0.6), 101: (100, 30, 0.05)},  # 101 exited; its pid is reused
    )
    monkeypatch.setattr(atla_cost, "_proc_table", fake)
    tree = atla_cost.TreeCpu(subreaper=False)
    for _ in range(3):
        tree.sample()
    assert tree.seen == {(100, 10): 0.6, (101, 20): 0.4, (101, 30): 0.05}
    assert tree.children() == pytest.approx(1.05)


def test_tree_cpu_reaps_an_orphan_reparented_to_it(monkeypatch):
    """A grandchild is watched as a possible orphan; once reparented to this process it is reaped with wait4,
    whose final CPU replaces the last sample; one that vanishes under another parent is let go."""
    me = os.getpid()
    fake = _FakeProc(
        {me: (1, 1, 1.0), 100: (me, 10, 0.1), 200: (100, 20, 0.3), 300: (100, 30, 0.2)},
        {me: (1, 1, 1.0), 100: (me, 10, 0.1), 200: (me, 20, 0.7)},  # 100's children: 200 reparented, 300 gone
    )
    monkeypatch.setattr(atla_cost, "_proc_table", fake)
    reaped = []

    def wait4(pid, options):
        reaped.append(pid)
        return pid, 0, resource.struct_rusage((0.8, 0.1) + (0,) * 14)

    monkeypatch.setattr(atla_cost.os, "wait4", wait4)
    tree = atla_cost.TreeCpu(subreaper=False)
    tree.sample()
    assert set(tree.orphans) == {200, 300}
    tree.sample()
    assert reaped == [200] and tree.orphans == {}
    assert tree.seen[(200, 20)] == pytest.approx(0.9)  # wait4's utime + stime, more than the 0.7 last sampled
    assert tree.seen[(300, 30)] == 0.2


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_proc_table_reads_a_real_child():
    """The /proc fields: a child blocked on its stdin is in the table with this process as its parent."""
    proc = subprocess.Popen([sys.executable, "-c", "import sys; sys.stdin.read()"], stdin=subprocess.PIPE)
    try:
        table = atla_cost._proc_table()
        assert table[proc.pid][0] == os.getpid() and table[proc.pid][2] >= 0.0
        tree = atla_cost.TreeCpu(subreaper=False)
        tree.sample()
        assert any(pid == proc.pid for pid, _start in tree.seen)
    finally:
        proc.stdin.close()
        proc.wait()


def _run(kind, wall, cpu, steps=4096, start=(), phases=()):
    return {"kind": kind, "learn_wall_s": wall, "learn_cpu_s": cpu, "agent_timesteps": steps,
            "start": [{"wall_s": w, "cpu_s": c} for w, c in start],
            "phases": [{"wall_s": w, "cpu_s": c} for w, c in phases]}


def test_summarise_ratios_and_steady_state():
    runs = [_run("plain", 10.0, 8.0),
            _run("atla", 40.0, 30.0, start=[(2.0, 1.0)], phases=[(6.0, 5.0), (5.0, 4.0), (5.0, 4.0)]),
            _run("plain", 14.0, 12.0)]
    s = atla_cost.summarise(runs)
    assert s["agent_timesteps"] == 4096
    assert s["wall_ratio"] == pytest.approx(40.0 / 12.0) and s["cpu_ratio"] == pytest.approx(30.0 / 10.0)
    # steady: without the start (build) and phase 0, not the mean phase
    assert s["steady_wall_ratio"] == pytest.approx((40.0 - 2.0 - 6.0) / 12.0)
    assert s["steady_cpu_ratio"] == pytest.approx((30.0 - 1.0 - 5.0) / 10.0)
    assert s["phase_share_of_atla_cpu"] == pytest.approx(13.0 / 30.0)
    assert s["plain_drift_wall"] == pytest.approx(1.4) and s["plain_drift_cpu"] == pytest.approx(1.5)


def test_summarise_refuses_unequal_agent_steps():
    with pytest.raises(ValueError, match="different numbers of agent steps"):
        atla_cost.summarise([_run("plain", 1.0, 1.0), _run("atla", 2.0, 2.0, steps=8192)])
