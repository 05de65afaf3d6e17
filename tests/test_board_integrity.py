"""A board strangers cannot game or crash: content-keyed caches, validation equal to a re-run, no
orphans after a kill -9, and one-line errors (exit 2) for hostile or malformed input.

Everything here is fast: submits run with a stand-in for the sandboxed cell (the cache is what is tested),
tampered entries are copies of the committed ones, and the kill -9 cases kill a small driver process.
"""

from __future__ import annotations

import copy
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from robust_rl.cli import main
from robust_rl.io import atomic_write, sha256_file
from robust_rl.leaderboard import find_entries, load_entry
from robust_rl.leaderboard import protocol as P
from robust_rl.leaderboard.validate import check_entry_consistency, recompute

ROOT = Path(__file__).resolve().parents[1]
TESTS = Path(__file__).resolve().parent
BOARD = ROOT / "results" / "leaderboard"
ZOO = ROOT / "robust_rl" / "agents" / "zoo"
LLC = "LunarLanderContinuous-v3"
LLC_TRACK = f"{LLC}__action-l2l2-h5"
# a frozen protocol-3 entry (tests/data/leaderboard/README.md), not the live board
LLC_ENTRY = ROOT / "tests" / "data" / "leaderboard" / LLC_TRACK / "ppo-LunarLanderContinuous-v3.json"
MODEL_A = ZOO / "ppo-LunarLanderContinuous-v3" / "model.zip"
MODEL_B = ZOO / "ppo-las-LunarLanderContinuous-v3" / "model.zip"
SCORED = ("clean", "budgets", "robust_auc", "flags", "seeds", "model_sha256", "obs_norm_sha256")


def one_line_exit_2(argv, capsys, match: str | None = None) -> str:
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2, (code, err)
    assert len(err.splitlines()) == 1 and "Traceback" not in err and len(err) < 600, err
    if match is not None:
        assert match in err, err
    return err


# -- item 2: the submit cache is keyed on content -------------------------------------------------------------
def _fake_cell(ran: list):
    """A stand-in for the sandboxed cell: numbers that depend on the model's and the statistics' bytes, so an
    entry made from cached cells of another model shows it."""
    def run(cell, out_dir):
        ran.append(cell["cell"])
        salt = int(sha256_file(cell["model"])[:6], 16) % 997
        if cell["obs_norm"]:
            salt += int(sha256_file(cell["obs_norm"])[:6], 16) % 97
        seeds = P.protocol_seeds(quick=cell["quick"])
        if cell["kind"] == "adversary":
            result = {"adversary": cell["adversary"], "wall_s": 0.0, "cpu_s": 0.0}
        elif cell["kind"] == "clean":
            result = {"seeds": seeds["clean"], "returns": [float(salt + i) for i in range(len(seeds["clean"]))]}
        else:
            n = cell["episodes"]
            result = {"seeds": seeds["attack"][:n], "configs": {},
                      "attacks": {a: [float(salt - 10 * k - cell["budget"] * 7 + i) for i in range(n)]
                                  for k, a in enumerate(cell["attacks"])}}
        atomic_write(Path(out_dir) / "cells" / f"{cell['cell']}.json",
                     json.dumps({"config": cell, "result": result, "wall_s": 0.0}), mkdir=True)
        return {"cell": cell["cell"], "wall_s": 0.0}

    return run


def _submit(model: Path, tmp_path: Path, env=LLC, obs_norm=None) -> dict:
    from robust_rl.leaderboard.submit import submit

    path = submit(model, env_id=env, algo="ppo", name="same-path", obs_norm=obs_norm, quick=True,
                  out=tmp_path / "board", work_dir=tmp_path / "work")
    return load_entry(path)


def test_a_different_model_at_the_same_path_recomputes_every_cell(tmp_path, monkeypatch) -> None:
    from robust_rl.leaderboard import submit as S

    ran: list = []
    monkeypatch.setattr(S, "run_protocol_cell", _fake_cell(ran))
    model = tmp_path / "model.zip"
    shutil.copyfile(MODEL_A, model)
    first = _submit(model, tmp_path)
    n_cells = len(ran)
    assert n_cells == 2 + len(first["budgets"])  # adversary, clean, one per budget
    ran.clear()
    again = _submit(model, tmp_path)
    assert ran == [] and all(again[k] == first[k] for k in SCORED)  # the same content: every cell reused
    shutil.copyfile(MODEL_B, model)  # another model at the same path, the same work dir
    second = _submit(model, tmp_path)
    assert len(ran) == n_cells, f"cells reused for another model: only {ran} ran"
    assert second["model_sha256"] == sha256_file(MODEL_B) != first["model_sha256"]
    assert second["clean"]["returns"] != first["clean"]["returns"]  # the numbers are the new model's


def test_new_statistics_or_code_recompute_too(tmp_path, monkeypatch) -> None:
    import robust_rl
    from robust_rl.leaderboard import submit as S
    from robust_rl.security.safe_stats import convert_stats

    ran: list = []
    monkeypatch.setattr(S, "run_protocol_cell", _fake_cell(ran))
    hopper = ZOO / "ppo-Hopper-v5"
    stats = convert_stats(hopper / "vecnormalize.pkl", tmp_path / "stats.npz")
    first = _submit(hopper / "model.zip", tmp_path, env="Hopper-v5", obs_norm=stats)
    n_cells = len(ran)
    data = dict(np.load(stats))
    data["mean"] = data["mean"] + 1.0
    np.savez(stats, **data)  # other statistics at the same path
    ran.clear()
    second = _submit(hopper / "model.zip", tmp_path, env="Hopper-v5", obs_norm=stats)
    assert len(ran) == n_cells and second["obs_norm_sha256"] != first["obs_norm_sha256"]
    ran.clear()
    real = robust_rl.code_version
    monkeypatch.setattr(robust_rl, "code_version", lambda: {**real(), "commit": "f" * 40})
    _submit(hopper / "model.zip", tmp_path, env="Hopper-v5", obs_norm=stats)
    assert len(ran) == n_cells  # another commit: nothing cached under the old code is reused


# -- item 4: build and verify --check-only refuse what a re-run would refuse -----------------------------------
def _committed() -> dict:
    return json.loads(LLC_ENTRY.read_text())


def _refresh(e: dict) -> dict:
    """Recompute every summary and flag from the per-seed numbers: a tampered entry that is self-consistent."""
    e.update(recompute(e))
    return e


def _drop_attacks(e: dict, names=("plan", "learned")) -> dict:
    for cell in e["budgets"]:
        for n in names:
            cell["attacks"].pop(n)
    if e.get("effort"):
        for n in names:
            e["effort"]["attacks_more_effort"].pop(n)
        b = e["effort"]["budget"]
        at = next(c for c in e["budgets"] if c["budget"] == b)
        table = np.array([s["returns"] for s in at["attacks"].values()])
        e["effort"]["worst"] = float(table.min(axis=0)[:len(e["effort"]["seeds"])].mean())
    return _refresh(e)


def _budgets_over_100(e: dict) -> dict:
    for cell in e["budgets"]:
        cell["budget"] /= 100
    e["threat_model"]["budgets"] = [b / 100 for b in e["threat_model"]["budgets"]]
    e["effort"]["budget"] /= 100
    return _refresh(e)


def _changed_budget(e: dict) -> dict:
    e["budgets"][0]["budget"] = 0.75
    return _refresh(e)


def _made_up_track(e: dict) -> dict:
    e.update(threat="made-up", track=f"{LLC}__made-up")
    e["threat_model"]["name"] = "made-up"
    return e


def _made_up_env(e: dict) -> dict:
    e.update(env="MadeUp-v0", track="MadeUp-v0__action-l2l2-h5")
    return e


def _removed_flag(e: dict) -> dict:
    e["flags"].pop(0)
    return e


def _ci_without_mean(e: dict) -> dict:
    m = e["budgets"][2]["worst"]["mean"]
    e["budgets"][2]["worst"]["ci95"] = [m + 1.0, m + 2.0]
    return e


def _auc_ci_moved(e: dict) -> dict:
    lo, hi = e["robust_auc"]["ci95"]
    e["robust_auc"]["ci95"] = [lo + 0.01, hi + 0.01]
    return e


def _bad_threat_sha(e: dict) -> dict:
    e["threat_model"]["sha256"] = "D" * 64
    return e


def _quick_seeds(e: dict) -> dict:
    e["seeds"]["attack"] = e["seeds"]["attack"][::-1]
    for cell in e["budgets"]:
        for s in [cell["worst"], *cell["attacks"].values()]:
            s["returns"] = s["returns"][::-1]
    e["effort"]["seeds"] = e["seeds"]["attack"][:5]
    return _refresh(e)


def _effort_unmoved(e: dict) -> dict:
    e["effort"]["moved"] = False
    e["flags"] = [f for f in e["flags"] if f["flag"] != "effort_sensitive"]
    return e


def _one_attack_better(e: dict) -> dict:
    e["budgets"][4]["attacks"]["plan"]["mean"] += 50.0  # a summary that is not the mean of its returns
    return e


TAMPERED = {
    "removed attacks, recomputed": (_drop_attacks, "not the suite"),
    "budgets / 100": (_budgets_over_100, "not the grid"),
    "a changed budget": (_changed_budget, "not the grid"),
    "a made-up track": (_made_up_track, "unknown threat model"),
    "a made-up env": (_made_up_env, "no leaderboard track"),
    "a removed flag": (_removed_flag, "flags"),
    "a CI without its mean": (_ci_without_mean, "does not contain its mean"),
    "the AUC's CI moved": (_auc_ci_moved, "robust_auc.ci95"),
    "a malformed sha256": (_bad_threat_sha, "sha256"),
    "seeds reordered": (_quick_seeds, "seeds.attack"),
    "the effort flag dropped": (_effort_unmoved, "effort.moved"),
    "a summary moved": (_one_attack_better, "mean"),
}


def test_every_committed_entry_passes_the_re_run_checks() -> None:
    found = find_entries(BOARD)  # load_entry: schema, arithmetic and check_entry_consistency
    assert len(found) >= 17
    for path, e in found:
        check_entry_consistency(e, where=str(path))


def _write(root: Path, e: dict) -> Path:
    path = root / e["track"] / f"{e['name']}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(e))
    return path


@pytest.mark.parametrize("case", list(TAMPERED))
def test_a_tampered_entry_is_refused_in_one_line(case, tmp_path, capsys) -> None:
    tamper, match = TAMPERED[case]
    e = tamper(copy.deepcopy(_committed()))
    from robust_rl.errors import UserError
    from robust_rl.leaderboard.entry import validate_entry

    with pytest.raises(UserError) as info:
        validate_entry(e, where="e.json")
        check_entry_consistency(e, where="e.json")
    msg = str(info.value)
    assert match in msg and "\n" not in msg and len(msg) < 600, msg
    path = _write(tmp_path, e)  # where it belongs: only the content is wrong
    one_line_exit_2(["leaderboard", "verify", str(path), "--check-only"], capsys, match)


def test_verify_check_only_and_build_refuse_a_tampered_entry(tmp_path, capsys) -> None:
    """The probe's case: plan and learned removed and everything recomputed consistently moved the entry's
    AUC from -0.361 to about -0.19, and both commands accepted it."""
    e = _drop_attacks(_committed())
    assert e["robust_auc"]["mean"] > _committed()["robust_auc"]["mean"] + 0.1
    path = _write(tmp_path / "board", e)
    one_line_exit_2(["leaderboard", "verify", str(path), "--check-only"], capsys, "not the suite")
    one_line_exit_2(["leaderboard", "build", "--out", str(tmp_path / "site"), "--root", str(tmp_path / "board")],
                    capsys, "not the suite")
    assert not (tmp_path / "site" / "index.html").exists()
    good = _write(tmp_path / "good", _committed())
    assert main(["leaderboard", "verify", str(good), "--check-only"]) == 0


# -- item 7: hostile or malformed input is one line, exit 2 ------------------------------------------------------
@pytest.mark.parametrize("body", ["[" * 100_000 + "]" * 100_000,
                                  '{"a": ' + "[" * 500 + "]" * 500 + "}"])
def test_a_deeply_nested_entry_is_one_line(tmp_path, capsys, body) -> None:
    path = tmp_path / "board" / LLC_TRACK / "deep.json"
    path.parent.mkdir(parents=True)
    path.write_text(body)
    one_line_exit_2(["leaderboard", "verify", str(path), "--check-only"], capsys, "nested")
    one_line_exit_2(["leaderboard", "build", "--out", str(tmp_path / "site"), "--root", str(tmp_path / "board")],
                    capsys, "nested")


@pytest.mark.parametrize("where", ["clean_return", "budget", "seed"])
def test_a_400_digit_integer_is_one_line(tmp_path, capsys, where) -> None:
    text = LLC_ENTRY.read_text()
    e = json.loads(text)
    big = "9" * 400
    if where == "clean_return":
        text = text.replace(json.dumps(e["clean"]["returns"][0]), big, 1)
    elif where == "budget":
        text = text.replace('"budget": 0.5', f'"budget": {big}', 1)
    else:
        text = text.replace(str(e["seeds"]["clean"][0]), big, 1)
    assert big in text
    path = tmp_path / "board" / LLC_TRACK / LLC_ENTRY.name
    path.parent.mkdir(parents=True)
    path.write_text(text)
    one_line_exit_2(["leaderboard", "verify", str(path), "--check-only"], capsys, "400 digits")
    one_line_exit_2(["leaderboard", "build", "--out", str(tmp_path / "site"), "--root", str(tmp_path / "board")],
                    capsys, "400 digits")


@pytest.mark.parametrize("literal", ["NaN", "Infinity", "1e999"])
def test_non_finite_numbers_are_one_line(tmp_path, capsys, literal) -> None:
    e = json.loads(LLC_ENTRY.read_text())
    text = LLC_ENTRY.read_text().replace(json.dumps(e["robust_auc"]["ci95"][0]), literal, 1)
    path = _write(tmp_path, e)
    path.write_text(text)
    one_line_exit_2(["leaderboard", "verify", str(path), "--check-only"], capsys, "finite")


def test_verify_of_an_entry_without_threat_is_one_line(tmp_path, capsys) -> None:
    e = _committed()
    del e["threat"]
    path = _write(tmp_path, e)
    one_line_exit_2(["leaderboard", "verify", str(path), "--model", str(MODEL_A)], capsys, "threat")
    one_line_exit_2(["leaderboard", "verify", str(path), "--check-only"], capsys, "threat")


def test_verify_model_dir_is_one_line(tmp_path, capsys) -> None:
    one_line_exit_2(["leaderboard", "verify", str(LLC_ENTRY), "--model", str(tmp_path)], capsys, "--model")
    one_line_exit_2(["leaderboard", "verify", str(LLC_ENTRY), "--model", str(MODEL_A), "--obs-norm",
                     str(tmp_path)], capsys, "--obs-norm")


def test_submit_work_dir_file_is_one_line(tmp_path, capsys) -> None:
    work = tmp_path / "work"
    work.write_text("a file")
    one_line_exit_2(["leaderboard", "submit", str(MODEL_A), "--env", LLC, "--algo", "ppo", "--name", "x",
                     "--quick", "--out", str(tmp_path / "board"), "--work-dir", str(work)], capsys, "--work-dir")
    (tmp_path / "out").write_text("a file")
    one_line_exit_2(["leaderboard", "submit", str(MODEL_A), "--env", LLC, "--algo", "ppo", "--name", "x",
                     "--quick", "--out", str(tmp_path / "out"), "--work-dir", str(tmp_path / "w")], capsys, "--out")


def test_build_out_file_is_one_line(tmp_path, capsys) -> None:
    site = tmp_path / "site"
    site.write_text("a file")
    one_line_exit_2(["leaderboard", "build", "--out", str(site), "--root", str(BOARD)], capsys, "--out")


def _sweep_grid(tmp_path, agent, **over) -> Path:
    raw = {"name": "t", "agents": [{"agent": str(agent), "env": "Pendulum-v1", "name": "tiny"}],
           "attacks": ["none", "mas"], "budgets": [1.0], "horizons": [3], "episodes": 1, "max_steps": 5}
    raw.update(over)
    path = tmp_path / "grid.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


def test_sweep_out_file_is_one_line(tiny_models, tmp_path, capsys) -> None:
    out = tmp_path / "out"
    out.write_text("a file")
    grid = _sweep_grid(tmp_path, tiny_models("ppo", "Pendulum-v1"))
    one_line_exit_2(["sweep", str(grid), "--out", str(out), "--no-progress"], capsys, "--out")


def test_attack_json_dir_is_one_line(tiny_models, tmp_path, capsys) -> None:
    agent = tiny_models("ppo", "Pendulum-v1")
    one_line_exit_2(["attack", "--agent", str(agent), "--env", "Pendulum-v1", "--attack", "none", "--episodes", "1",
                     "--no-progress", "--json", str(tmp_path)], capsys, "--json")


@pytest.mark.parametrize("extra,match", [
    (["--episodes", "1e11"], "--episodes"),
    (["--episodes", "100000000000"], "over the cap"),
    (["--horizon", "1e9"], "--horizon"),
    (["--horizon", "1000000000"], "over the cap"),
])
def test_huge_episodes_and_horizon_are_one_line(tiny_models, capsys, extra, match) -> None:
    agent = tiny_models("ppo", "Pendulum-v1")
    one_line_exit_2(["attack", "--agent", str(agent), "--env", "Pendulum-v1", "--attack", "las", "--budget", "1",
                     "--no-progress", *extra], capsys, match)


@pytest.mark.parametrize("over,match", [
    ({"horizons": [1_000_000_000]}, "over the cap"),
    ({"horizons": ["1e9"]}, "over the cap"),
    ({"episodes": 100_000_000_000}, "'episodes' must be between"),
    ({"episodes": "1e11"}, "'episodes' must be between"),
    ({"episodes": 2.5}, "whole number"),
    ({"budgets": [round(0.001 * i, 3) for i in range(1, 1201)], "horizons": list(range(1, 1001)),
      "spatial": ["l1", "l2"], "temporal": ["l1", "l2"], "attacks": ["mas"]}, "cells, over the cap"),
])
def test_huge_grids_are_one_line(tiny_models, tmp_path, capsys, over, match) -> None:
    grid = _sweep_grid(tmp_path, tiny_models("ppo", "Pendulum-v1"), **over)
    t0 = time.perf_counter()
    one_line_exit_2(["sweep", str(grid), "--out", str(tmp_path / "out"), "--no-progress"], capsys, match)
    assert time.perf_counter() - t0 < 30  # refused before any cell is built
    assert not (tmp_path / "out" / "cells").exists()


def test_a_4_8_million_cell_grid_is_refused_before_expansion(tiny_models) -> None:
    from robust_rl.eval.grid import GridError, parse_grid

    raw = {"agents": [{"agent": str(tiny_models("ppo", "Pendulum-v1")), "env": "Pendulum-v1"}] * 4,
           "attacks": ["random", "mas"], "budgets": [0.001 * i for i in range(1, 601)],
           "horizons": list(range(1, 501)), "spatial": ["l1", "l2"], "temporal": ["l2"]}
    with pytest.raises(GridError, match="4,800,000 cells"):
        parse_grid(raw)


# -- item 5: no orphans after a kill -9 ---------------------------------------------------------------------------
def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state not in ("Z", "X")


def _descendants(root: int) -> set[int]:
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            ppid = int(stat.read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
        children.setdefault(ppid, []).append(int(stat.parent.name))
    out, todo = set(), [root]
    while todo:
        for c in children.get(todo.pop(), []):
            if c not in out:
                out.add(c)
                todo.append(c)
    return out


def _gone_within(pids, seconds: float = 10.0) -> set[int]:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        left = {p for p in pids if _alive(p)}
        if not left:
            return set()
        time.sleep(0.1)
    return {p for p in pids if _alive(p)}


def _kill_all(pids) -> None:
    for p in pids:
        try:
            os.kill(p, signal.SIGKILL)
        except OSError:
            pass


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_a_killed_caller_takes_its_sandboxed_child_and_grandchild_with_it(tmp_path) -> None:
    pid_file = tmp_path / "pids"
    driver = tmp_path / "driver.py"
    driver.write_text(
        "import sys\n"
        f"sys.path.insert(0, {str(TESTS)!r})\n"
        "import sandbox_targets\n"
        "from robust_rl.security.sandbox import run_limited\n"
        "if __name__ == '__main__':\n"
        f"    run_limited(sandbox_targets.record_family, {str(pid_file)!r}, wall_s=600)\n")
    proc = subprocess.Popen([sys.executable, str(driver)], cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    family: set[int] = set()
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not pid_file.exists() and proc.poll() is None:
            time.sleep(0.05)
        assert pid_file.exists(), "the sandboxed child did not start"
        worker, supervisor, grandchild = map(int, pid_file.read_text().split())
        family = _descendants(proc.pid) | {worker, supervisor, grandchild}
        assert all(_alive(p) for p in (worker, grandchild))
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        left = _gone_within(family)
        assert not left, f"processes outlived the killed caller: {sorted(left)}"
    finally:
        proc.kill()
        _kill_all(family)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_a_killed_sweep_takes_its_manager_and_workers_with_it(tiny_models, tmp_path) -> None:
    """``sweep --workers 2`` with its progress bars: a Manager process, two workers, the resource tracker."""
    grid = _sweep_grid(tmp_path, tiny_models("ppo", "Pendulum-v1"), attacks=["none", "mas", "las"],
                       budgets=[0.5, 1.0, 1.5, 2.0], episodes=3, max_steps=200)
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "robust_rl.cli", "sweep", str(grid), "--out", str(out),
                             "--workers", "2"], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    family: set[int] = set()
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and len(family) < 4 and proc.poll() is None:  # manager, 2 workers,
            time.sleep(0.1)                                                               # resource tracker
            family = _descendants(proc.pid)
        assert len(family) >= 4, f"the sweep did not start its processes: {family}"
        # kill once a worker has finished a cell: the workers are past their start-up (imports take seconds at
        # load), so what is tested is the armed parent-death signal, not a worker that exits on its first look
        while time.monotonic() < deadline and not any((out / "cells").glob("*.json")) and proc.poll() is None:
            time.sleep(0.1)
        assert proc.poll() is None and any((out / "cells").glob("*.json")), "no cell finished while it ran"
        family = _descendants(proc.pid)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        left = _gone_within(family, seconds=30.0)
        assert not left, f"processes outlived the killed sweep: {sorted(left)}"
    finally:
        proc.kill()
        _kill_all(family)
