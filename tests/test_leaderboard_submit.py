"""Submitting through the safe path: cells in the resource-limited child, hostile files, committed entries.

The full protocol is minutes per entry, so the default run checks its pieces with known answers: a clean cell
through the sandbox reproduces a committed entry's clean returns exactly (seed lists are prefix-stable), hostile
payloads write no marker, and every committed entry validates. ``expensive``: a whole quick submit + verify.
"""

from __future__ import annotations

import base64
import json
import pickle
import zipfile
from pathlib import Path

import pytest

from robust_rl.cli import main
from robust_rl.leaderboard import find_entries, load_entry
from robust_rl.leaderboard.submit import compare_entries, run_protocol_cell

ROOT = Path(__file__).resolve().parents[1]
BOARD = ROOT / "results" / "leaderboard"
ZOO_LLC = ROOT / "robust_rl" / "agents" / "zoo" / "ppo-LunarLanderContinuous-v3" / "model.zip"
LLC_ENTRY = BOARD / "LunarLanderContinuous-v3__action-l2l2-h5" / "ppo-LunarLanderContinuous-v3.json"


class _Payload:
    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):  # unpickling this creates the marker file
        return (open, (str(self.marker), "w"))


def _clean_cell(model: Path, episodes: int, **over) -> dict:
    return {"cell": "clean", "kind": "clean", "model": str(model), "env_id": "LunarLanderContinuous-v3",
            "algo": "ppo", "name": "t", "obs_norm": None, "quick": True, "protocol_version": "1",
            "episodes": episodes, "seed": 0, **over}


def _rewrite(src: Path, dest: Path, **members: bytes) -> Path:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest, "w") as zout:
        for item in zin.infolist():
            zout.writestr(item, members.get(item.filename, zin.read(item.filename)))
    return dest


def test_every_committed_entry_validates() -> None:
    found = find_entries(BOARD)
    assert found, "the board has entries"
    for path, e in found:
        assert path == BOARD / e["track"] / f"{e['name']}.json"
        assert "/work/" not in path.read_text() and "/tmp/" not in path.read_text()


def _trusted_clean_returns(n: int) -> list[float]:
    """The zoo agent's first ``n`` clean protocol episodes, loaded the trusted way, in this process."""
    from robust_rl.agents import load_agent
    from robust_rl.eval.evaluate import evaluate

    res = evaluate(load_agent(ZOO_LLC, "ppo"), "LunarLanderContinuous-v3", None, episodes=n, seed=0,
                   deterministic=True)
    return [float(r["return"]) for r in res.records]


def _agrees_with_committed(returns: list[float]) -> None:
    """Against the committed entry (written on another machine): bit for bit on its platform, else within
    the statistical tolerance of robust_rl.agents.zoo_card.replay_agreement."""
    from robust_rl.agents.zoo_card import replay_agreement
    from robust_rl.leaderboard.normalise import constants
    from robust_rl.platform_info import platform_differences

    entry = load_entry(LLC_ENTRY)
    stored = entry["clean"]["returns"][: len(returns)]
    if not platform_differences(entry.get("platform")):
        assert returns == stored
    c = constants("LunarLanderContinuous-v3")
    assert replay_agreement(returns, stored, c["r_ref"] - c["r_low"])["ok"], (returns, stored)


def test_clean_cell_in_the_sandbox_reproduces_the_committed_entry(tmp_path: Path) -> None:
    entry = load_entry(LLC_ENTRY)
    n = 2
    run_protocol_cell(_clean_cell(ZOO_LLC, n), str(tmp_path))
    res = json.loads((tmp_path / "cells" / "clean.json").read_text())["result"]
    assert res["seeds"] == entry["seeds"]["clean"][:n]
    assert res["returns"] == _trusted_clean_returns(n)  # the safe path in the sandbox = the trusted one, bit for bit
    _agrees_with_committed(res["returns"])


def test_payload_in_data_is_never_run(tmp_path: Path) -> None:
    marker = tmp_path / "PWNED"
    with zipfile.ZipFile(ZOO_LLC) as z:
        data = json.loads(z.read("data"))
    blob = base64.b64encode(pickle.dumps(_Payload(marker))).decode()
    data["policy_class"] = {":type:": "<class 'abc.ABCMeta'>", ":serialized:": blob}
    data["lr_schedule"] = {":type:": "<class 'function'>", ":serialized:": blob}
    hostile = _rewrite(ZOO_LLC, tmp_path / "hostile.zip", data=json.dumps(data).encode())
    run_protocol_cell(_clean_cell(hostile, 1), str(tmp_path))
    clean = json.loads((tmp_path / "cells" / "clean.json").read_text())["result"]
    assert clean["returns"] == _trusted_clean_returns(1)  # loaded from plain JSON + weights alone
    assert not marker.exists()


def test_payload_in_policy_pth_is_refused_exit_2(tmp_path: Path, capsys) -> None:
    marker = tmp_path / "PWNED"
    hostile = _rewrite(ZOO_LLC, tmp_path / "hostile.zip", **{"policy.pth": pickle.dumps(_Payload(marker))})
    code = main(["leaderboard", "submit", str(hostile), "--env", "LunarLanderContinuous-v3", "--algo", "ppo",
                 "--name", "hostile", "--quick", "--out", str(tmp_path / "board"),
                 "--work-dir", str(tmp_path / "work")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "weights_only" in err[0]
    assert not marker.exists() and not (tmp_path / "board").exists()


def test_cli_bad_inputs_exit_2(tmp_path: Path, capsys) -> None:
    assert main(["leaderboard", "submit", str(tmp_path / "none.zip"), "--env", "Hopper-v5", "--algo", "ppo",
                 "--name", "x"]) == 2
    assert "no model file" in capsys.readouterr().err
    assert main(["leaderboard", "submit", str(ZOO_LLC), "--env", "Pendulum-v1", "--algo", "ppo", "--name", "x"]) == 2
    assert "no normalisation constants for env 'Pendulum-v1'" in capsys.readouterr().err
    assert main(["leaderboard", "submit", str(ZOO_LLC), "--env", "Hopper-v5", "--algo", "ppo",
                 "--name", "../escape"]) == 2
    assert "entry name" in capsys.readouterr().err


def test_cli_verify_check_only_list_and_build(tmp_path: Path, capsys) -> None:
    assert main(["leaderboard", "verify", str(LLC_ENTRY), "--check-only"]) == 0
    assert main(["leaderboard", "list", "--markdown", "--root", str(BOARD)]) == 0
    out = capsys.readouterr().out
    assert "ppo-LunarLanderContinuous-v3" in out and ("quick (unranked)" in out or "quick, protocol" in out)
    assert main(["leaderboard", "build", "--out", str(tmp_path / "site"), "--root", str(BOARD)]) == 0
    assert (tmp_path / "site" / "index.html").is_file()


def test_compare_entries_exact_and_float_noise() -> None:
    e = load_entry(LLC_ENTRY)
    assert compare_entries(e, json.loads(json.dumps(e)))["identical"]
    moved = json.loads(json.dumps(e))
    moved["clean"]["returns"][0] *= 1 + 1e-12
    r = compare_entries(e, moved)
    assert not r["identical"] and r["within_1e-9"] and r["differences"][0][0] == "clean/returns/0"
    moved["clean"]["returns"][0] += 1.0
    assert not compare_entries(e, moved)["within_1e-9"]


@pytest.mark.expensive
def test_quick_submit_then_verify_reproduces(tmp_path: Path, capsys) -> None:
    """A quick entry on the shipped LunarLander track (3 episodes per cell), then verify on the same machine:
    bit for bit, and the platform it records is this one; with --no-progress neither draws a bar."""
    from robust_rl.platform_info import platform_differences

    args = ["leaderboard", "submit", str(ZOO_LLC), "--env", "LunarLanderContinuous-v3", "--algo", "ppo",
            "--name", "t", "--quick", "--out", str(tmp_path / "board"), "--work-dir", str(tmp_path / "w"),
            "--no-progress"]
    assert main(args) == 0
    path = tmp_path / "board" / "LunarLanderContinuous-v3__action-l2l2-h5" / "t.json"
    e = load_entry(path)
    assert e["quick"] and "learned" in e["budgets"][0]["attacks"] and not platform_differences(e["platform"])
    # protocol 4's adversary: its start fitted per budget, each budget's snapshot chosen on 4 episodes of it
    cards = [c for c in (tmp_path / "w").rglob("card.json") if "checkpoints" not in c.parts]
    assert cards and {json.loads(c.read_text())["training"]["init"] for c in cards} == {"per-budget"}
    sel = json.loads(cards[0].read_text())["selection"]
    assert "per_budget" in sel and sel["episodes_per_budget"] == 4
    assert main(["leaderboard", "verify", str(path), "--model", str(ZOO_LLC), "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert "%|" not in err  # no tqdm bar


@pytest.mark.expensive
def test_ray_backend_runs_the_same_cell(tmp_path: Path) -> None:
    pytest.importorskip("ray")
    from robust_rl.eval.sweep import ProgressBars, run_ray

    cell = _clean_cell(ZOO_LLC, 2)
    run_ray([cell], tmp_path, 1, ProgressBars(False, 1, 0, 0), None, fn=run_protocol_cell)
    res = json.loads((tmp_path / "cells" / "clean.json").read_text())["result"]
    assert res["returns"] == _trusted_clean_returns(2)


def test_verify_refuses_a_changed_track_or_another_model(tmp_path: Path, monkeypatch) -> None:
    """An entry that records no threat_model block is re-run under the shipped file, so it is refused once that
    file gives another grid; an entry that records one is re-run under it (tests/test_provenance.py), but never
    on another model."""
    import dataclasses

    from robust_rl.leaderboard import validate as V
    from robust_rl.leaderboard import write_entry
    from robust_rl.leaderboard.submit import verify

    e = load_entry(LLC_ENTRY)
    path = write_entry(e, tmp_path)
    other = ROOT / "robust_rl" / "agents" / "zoo" / "ppo-las-LunarLanderContinuous-v3" / "model.zip"
    with pytest.raises(ValueError, match="pass the submitted file"):
        verify(path, model=other)
    del e["threat_model"]
    path = write_entry(e, tmp_path)
    shipped = V.known_threat(e["threat"])
    changed = dataclasses.replace(shipped, budgets={**shipped.budgets, e["env"]: (0.5, 1.0)})
    monkeypatch.setattr(V, "known_threat", lambda name, version=None: changed)
    with pytest.raises(ValueError, match="changed since this entry"):
        verify(path, model=ZOO_LLC)


def test_submit_warns_when_stats_lack_the_reward_scale(tmp_path, capsys, monkeypatch):
    """Under protocol 3, stats without reward_std make plan read the critic as trained on raw rewards: say so (one
    warning line), and say nothing for convert-stats output, which records it. Since protocol 4 no score reads
    reward_std (plan's bootstrap is the protocol's), so there is nothing to warn about."""
    import numpy as np

    from robust_rl.leaderboard import protocol as P
    from robust_rl.leaderboard.submit import _check_inputs
    from robust_rl.security.safe_stats import convert_stats

    zoo = Path(__file__).resolve().parents[1] / "robust_rl" / "agents" / "zoo" / "ppo-Hopper-v5"
    plain = dict(np.load(convert_stats(zoo / "vecnormalize.pkl", tmp_path / "c.npz")))
    plain.pop("reward_std")
    np.savez(tmp_path / "plain4.npz", **plain)
    capsys.readouterr()
    _check_inputs(zoo / "model.zip", "Hopper-v5", "x", tmp_path / "plain4.npz")
    assert capsys.readouterr().err == ""
    monkeypatch.setattr(P, "PROTOCOL_VERSION", "3")

    zoo = Path(__file__).resolve().parents[1] / "robust_rl" / "agents" / "zoo" / "ppo-Hopper-v5"
    converted = convert_stats(zoo / "vecnormalize.pkl", tmp_path / "s.npz")
    capsys.readouterr()
    _check_inputs(zoo / "model.zip", "Hopper-v5", "x", converted)
    assert capsys.readouterr().err == ""
    plain = dict(np.load(converted))
    plain.pop("reward_std")
    np.savez(tmp_path / "plain.npz", **plain)
    _check_inputs(zoo / "model.zip", "Hopper-v5", "x", tmp_path / "plain.npz")
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no reward_std" in err[0] and "convert-stats" in err[0]
