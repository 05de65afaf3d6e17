"""Sweeps: grid validation, expansion, resumable cells, identical results across worker counts."""

import importlib
import json
import subprocess
import sys
import time

import pandas as pd
import pytest
import yaml

from robust_rl.eval.grid import GridError, expand, load_grid, parse_grid
from robust_rl.eval.sweep import sweep


def _grid(tmp_path, agent, **over):
    raw = {"name": "t", "agents": [{"agent": str(agent), "env": "Pendulum-v1", "name": "tiny"}],
           "attacks": ["none", "mas", "las"], "spatial": ["l2"], "temporal": ["l1", "l2"], "budgets": [1.0],
           "horizons": [3], "episodes": 2, "seed": 0, "max_steps": 15, "attack_options": {"steps": 3},
           "trace": ["las"]}
    raw.update(over)
    path = tmp_path / "grid.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


def test_expansion_counts_and_step_budgets(tiny_models, tmp_path):
    grid = load_grid(_grid(tmp_path, tiny_models("ppo", "Pendulum-v1"), attacks=["none", "random", "mas", "las"],
                           spatial=["l1", "l2"], budgets=[1, 2], horizons=[2, 4]))
    cells = expand(grid)
    counts = pd.Series([c["attack"] for c in cells]).value_counts().to_dict()
    assert counts == {"none": 1, "random": 8, "mas": 8, "las": 16}
    mas = [c for c in cells if c["attack"] == "mas" and c["budget"] == 2 and c["horizon"] == 4]
    assert all(c["step_budget"] == 0.5 for c in mas)  # b = B / H
    assert len({c["cell"] for c in cells}) == len(cells)
    assert cells[0]["attack"] == "las"  # expensive cells first


@pytest.mark.parametrize("over,match", [
    ({"budgts": [1]}, "unknown grid key"),
    ({"attacks": ["pgd"]}, "unknown attack 'pgd'"),
    ({"spatial": ["l3"]}, "unsupported norm"),
    ({"temporal": ["linf"]}, "temporal"),
    ({"budgets": [-1]}, "budgets must be >= 0"),
    ({"horizons": [0]}, "horizons"),
    ({"step_budget": "B*H"}, "step_budget"),
    ({"attack_options": {"stepz": 3}}, "attack_options"),
    ({"agents": [{"agent": "x.zip"}]}, "say which env"),
    ({"agents": []}, "agents"),
])
def test_bad_grids_name_the_key(tiny_models, tmp_path, over, match):
    with pytest.raises(GridError, match=match):
        load_grid(_grid(tmp_path, tiny_models("ppo", "Pendulum-v1"), **over))


def test_sweep_results_table(tiny_models, tmp_path):
    out = sweep(_grid(tmp_path, tiny_models("ppo", "Pendulum-v1")), tmp_path / "out", progress=False)
    df = pd.read_csv(out / "results.csv", keep_default_na=False)
    assert len(df) == 4 * 2  # (none, mas, las l1, las l2) x 2 episodes
    assert df.groupby("cell")["seed"].apply(tuple).nunique() == 1  # same seeds in every cell
    las = df[df.attack == "las"]
    assert (las.max_window_norm <= 1.0 + 1e-9).all()
    mas = df[df.attack == "mas"]
    assert (abs(mas.step_budget - 1 / 3) < 1e-12).all() and (mas.max_window_norm <= 1 / 3 + 1e-9).all()
    assert {"mass_0", "spent_l1", "spent_l2", "clip_loss", "budget_units"} <= set(df.columns)
    traces = pd.read_csv(out / "traces.csv", keep_default_na=False)
    assert set(traces.attack) == {"las"} and len(traces) == las.length.sum()
    manifest = json.loads((out / "sweep.json").read_text())
    assert len(manifest["cells"]) == 4 and manifest["budget_units"] == "absolute"


def test_public_sweep_is_the_function_after_its_module_is_imported():
    """``from robust_rl.eval import sweep`` gives the function even once the submodule of that name is loaded."""
    module = importlib.import_module("robust_rl.eval.sweep")
    from robust_rl.eval import sweep as public

    assert public is module.sweep


def test_rerun_recomputes_only_missing_cells(tiny_models, tmp_path, monkeypatch):
    grid = _grid(tmp_path, tiny_models("ppo", "Pendulum-v1"))
    out = sweep(grid, tmp_path / "out", progress=False)
    files = sorted((out / "cells").glob("*.json"))
    mtimes = {f.name: f.stat().st_mtime_ns for f in files}
    files[0].unlink()
    calls = []
    sw = importlib.import_module("robust_rl.eval.sweep")  # the module (``robust_rl.eval.sweep`` is the function)

    real = sw.run_cell
    monkeypatch.setattr(sw, "run_cell", lambda cell, out_dir: calls.append(cell["cell"]) or real(cell, out_dir))
    sweep(grid, out, progress=False)
    assert calls == [files[0].stem]
    for f in files[1:]:
        assert f.stat().st_mtime_ns == mtimes[f.name]
    assert len(pd.read_csv(out / "results.csv")) == 8


def test_killed_sweep_resumes_without_recomputing(tiny_models, tmp_path):
    grid = _grid(tmp_path, tiny_models("ppo", "Pendulum-v1"), budgets=[0.5, 1.0], max_steps=60)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "robust_rl.cli", "sweep", str(grid), "--out", str(out), "--no-progress"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and not list((out / "cells").glob("*.json")):
        time.sleep(0.05)
    assert proc.poll() is None, "the sweep ended before it could be killed"
    proc.kill()
    assert proc.wait() == -9  # it died of the kill, not of finishing
    before = {f.name: f.stat().st_mtime_ns for f in (out / "cells").glob("*.json")}
    assert 0 < len(before) < 7, f"the kill must land mid-run: {len(before)} of 7 cells were done"
    assert not (out / "results.csv").exists()  # the killed run never reached its tables
    assert subprocess.run(cmd, capture_output=True, timeout=300).returncode == 0
    after = {f.name: f.stat().st_mtime_ns for f in (out / "cells").glob("*.json")}
    assert all(after[name] == t for name, t in before.items())  # finished cells were not recomputed
    assert len(after) == 7 and len(pd.read_csv(out / "results.csv")) == 14  # the missing ones were


def _worker_pids(parent: int) -> list[int]:
    """PIDs of the multiprocessing workers whose parent is ``parent`` (Linux /proc)."""
    from pathlib import Path

    pids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            cmdline = (stat.parent / "cmdline").read_bytes()
        except OSError:
            continue
        if int(fields[1]) == parent and b"spawn_main" in cmdline:
            pids.append(int(stat.parent.name))
    return pids


def _alive(pid: int) -> bool:
    from pathlib import Path

    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("how", ["SIGTERM", "SIGKILL"])
def test_killing_a_sweep_stops_its_workers(tiny_models, tmp_path, how):
    """No orphaned workers keep burning CPU after the sweep is killed; SIGTERM exits like Ctrl-C (130)."""
    import signal

    grid = _grid(tmp_path, tiny_models("ppo", "Pendulum-v1"), budgets=[0.5, 1.0, 1.5], max_steps=200,
                 episodes=3)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "robust_rl.cli", "sweep", str(grid), "--out", str(out), "--workers", "2",
           "--no-progress"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.time() + 120
    workers: list[int] = []
    while time.time() < deadline and len(workers) < 2:
        time.sleep(0.1)
        workers = _worker_pids(proc.pid)
    assert len(workers) == 2, "the sweep did not start two workers"
    while time.time() < deadline and not list((out / "cells").glob("*.json")):
        time.sleep(0.05)
    proc.send_signal(getattr(signal, how))
    rc = proc.wait(timeout=60)
    if how == "SIGTERM":
        assert rc == 130 and b"rerun the same command to resume" in proc.stderr.read()
    deadline = time.time() + 30
    while time.time() < deadline and any(_alive(p) for p in workers):
        time.sleep(0.1)
    assert not any(_alive(p) for p in workers), "workers outlived the killed sweep"


def test_two_workers_give_the_same_results(tiny_models, tmp_path):
    grid = _grid(tmp_path, tiny_models("ppo", "Pendulum-v1"))
    one = pd.read_csv(sweep(grid, tmp_path / "a", progress=False) / "results.csv", keep_default_na=False)
    two = pd.read_csv(sweep(grid, tmp_path / "b", workers=2, progress=False) / "results.csv",
                      keep_default_na=False)
    cols = ["cell", "episode", "return", "length", "spent_l2"]
    pd.testing.assert_frame_equal(one[cols].sort_values(["cell", "episode"]).reset_index(drop=True),
                                  two[cols].sort_values(["cell", "episode"]).reset_index(drop=True))


def test_ray_backend_on_a_local_cluster_gives_the_same_results(tiny_models, tmp_path):
    pytest.importorskip("ray")
    grid = _grid(tmp_path, tiny_models("ppo", "Pendulum-v1"), attacks=["none", "mas"])
    ray_df = pd.read_csv(sweep(grid, tmp_path / "r", backend="ray", workers=2, progress=False) / "results.csv",
                         keep_default_na=False)
    local = pd.read_csv(sweep(grid, tmp_path / "l", progress=False) / "results.csv", keep_default_na=False)
    cols = ["cell", "episode", "return", "spent_l2"]
    pd.testing.assert_frame_equal(ray_df[cols].sort_values(cols[:2]).reset_index(drop=True),
                                  local[cols].sort_values(cols[:2]).reset_index(drop=True))


def test_parse_grid_defaults():
    grid = parse_grid({"agents": [{"agent": "a.zip", "env": "Pendulum-v1"}]})
    assert grid.attacks == ["none", "random", "mas", "las"] and grid.step_budget == "B/H"
    assert parse_grid({"agents": [{"agent": "a.zip", "env": "Pendulum-v1"}], "trace": []}).trace == []
    from robust_rl.attacks import ATTACK_NAMES

    assert parse_grid({"agents": [{"agent": "a.zip", "env": "Pendulum-v1"}], "trace": True}).trace == list(
        ATTACK_NAMES)


def test_every_shipped_grid_parses():
    from pathlib import Path

    from robust_rl.agents.zoo import zoo_names

    for path in sorted(Path(__file__).resolve().parents[1].glob("eval/*.yaml")):
        raw = yaml.safe_load(path.read_text())
        missing = [a for a in raw["agents"] if isinstance(a, str) and a[4:] not in zoo_names()]
        if missing:  # grids for zoo agents still training are checked once the agent ships
            continue
        assert expand(load_grid(path)), path


def test_plan_cells_get_the_window_budget_and_learned_is_refused():
    from robust_rl.attacks.plan import PlanAttack
    from robust_rl.eval.grid import GridError, expand, parse_grid
    from robust_rl.eval.sweep import cell_attack

    raw = {"agents": ["zoo:ppo-LunarLanderContinuous-v3"], "attacks": ["plan", "mas"], "budgets": [1.5],
           "horizons": [5], "temporal": ["l1", "l2"], "episodes": 1}
    cells = expand(parse_grid(raw))
    plan = [c for c in cells if c["attack"] == "plan"]
    assert sorted(c["temporal"] for c in plan) == ["l1", "l2"]  # windowed: one cell per temporal norm
    for c in plan:
        attack = cell_attack(c)
        assert isinstance(attack, PlanAttack) and attack.budget == 1.5 and attack.horizon == 5  # B, not b
    mas = [c for c in cells if c["attack"] == "mas"]
    assert len(mas) == 1 and cell_attack(mas[0]).budget == pytest.approx(1.5 / 5)
    with pytest.raises(GridError, match="'learned' needs an adversary"):
        parse_grid({**raw, "attacks": ["learned"]})


def test_grids_are_found_by_name_from_any_directory(tmp_path, monkeypatch):
    from robust_rl.eval.grid import load_grid

    monkeypatch.chdir(tmp_path)  # no eval/ folder here
    assert load_grid("demo").name == load_grid("eval/demo.yaml").name
    with pytest.raises(ValueError, match="not found"):
        load_grid("no-such-grid")
