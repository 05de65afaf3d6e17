"""benchmarks/atla_cost.py: the process-tree CPU count (forks that RUSAGE_CHILDREN never sees) and the ratios."""

from __future__ import annotations

import importlib.util
import resource
import subprocess
import sys
import time
from pathlib import Path

import pytest

spec = importlib.util.spec_from_file_location("atla_cost", Path(__file__).parents[1] / "benchmarks" / "atla_cost.py")
atla_cost = importlib.util.module_from_spec(spec)
spec.loader.exec_module(atla_cost)

BURN = 0.6  # CPU seconds each test process burns

# A process that ignores SIGCHLD (as the env servers do) forks a child that burns BURN CPU-s; the kernel reaps
# the child, so its CPU reaches nobody's RUSAGE_CHILDREN. ORPHAN: the parent exits while the child still burns.
_TREE = """
import os, signal, sys, time
signal.signal(signal.SIGCHLD, signal.SIG_IGN)
if os.fork() == 0:
    t = time.process_time()
    while time.process_time() - t < {burn}:
        pass
    os._exit(0)
if {orphan}:
    time.sleep(0.3)  # the sampler sees the child under us, then we exit and it is reparented
else:
    try:
        os.wait()  # with SIGCHLD ignored: blocks until the child is gone (reaped by the kernel), then ECHILD
    except ChildProcessError:
        pass
"""


def _children_rusage() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc and prctl are Linux's")
@pytest.mark.parametrize("orphan", [False, True])
def test_tree_cpu_counts_auto_reaped_and_orphaned_forks(orphan):
    tree = atla_cost.TreeCpu(period=0.05)
    tree.start()
    try:
        r0, t0 = _children_rusage(), tree.total()
        # descendants this process already has (under xdist: a multiprocessing forkserver, env servers of earlier
        # tests) are not part of the experiment; only orphans that appear from here on are waited for
        before = set(tree.orphans)
        # Not an orphan: the parent outlives the child (auto-reaped). Orphan: the parent exits after 0.3 s,
        # the child is reparented to us (subreaper) and reaped by the sampler.
        proc = subprocess.Popen([sys.executable, "-c", _TREE.format(burn=BURN, orphan=orphan)])
        proc.wait()
        if orphan:
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline and set(tree.orphans) - before:
                time.sleep(0.05)
            assert not set(tree.orphans) - before, "the orphan was neither reaped nor seen to go"
        tree_delta, rusage_delta = tree.total() - t0, _children_rusage() - r0
    finally:
        tree.stop.set()
        tree.join()
        atla_cost._set_subreaper(False)
    # The fork's BURN seconds are in the tree count (minus at most one sampling period when not reaped here).
    assert tree_delta >= BURN - 0.1
    if orphan:  # reaped here with wait4: RUSAGE_CHILDREN has it too, and both agree
        assert abs(rusage_delta - tree_delta) < 0.1
    else:  # auto-reaped: missing from RUSAGE_CHILDREN, which holds only the intermediate process's start-up
        assert rusage_delta < tree_delta - (BURN - 0.15)
    assert len(tree.seen) >= 2  # the intermediate process and its fork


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
