"""``robust-rl leaderboard submit zoo:NAME``: the shipped model, its env and algo from its card, and its
observation statistics converted from the zoo's own vecnormalize.pkl; a wrong name is one line listing close
names. No protocol is run: ``--dry-run`` stops after the plan, and the real path runs against a stand-in
``submit``."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from robust_rl.agents.zoo import ZOO_DIR
from robust_rl.cli import main
from robust_rl.cli.leaderboard import resolve_submission
from robust_rl.errors import UserError
from robust_rl.io import sha256_file
from robust_rl.security.safe_stats import read_obs_stats

ROOT = Path(__file__).resolve().parents[1]
HOPPER_ENTRY = ROOT / "results" / "leaderboard" / "Hopper-v5__action-l2l2-h5" / "ppo-Hopper-v5.json"


def _one_line_exit_2(argv, capsys) -> str:
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2, (code, err)
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


def test_zoo_name_resolves_model_env_algo_name_and_statistics(tmp_path: Path) -> None:
    plan = resolve_submission("zoo:ppo-Hopper-v5", env=None, algo=None, name=None, obs_norm=None,
                              stats_dir=tmp_path)
    assert plan["model"] == ZOO_DIR / "ppo-Hopper-v5" / "model.zip"
    assert (plan["env"], plan["algo"], plan["name"], plan["zoo"]) == ("Hopper-v5", "ppo", "ppo-Hopper-v5",
                                                                       "ppo-Hopper-v5")
    assert plan["convert"] == ZOO_DIR / "ppo-Hopper-v5" / "vecnormalize.pkl"
    assert plan["obs_norm"] == tmp_path / "ppo-Hopper-v5.npz" and not plan["obs_norm"].exists()  # not yet written


def test_zoo_agent_without_statistics_gets_none_and_flags_that_agree_pass() -> None:
    plan = resolve_submission("zoo:ppo-LunarLanderContinuous-v3", env="LunarLanderContinuous-v3", algo="PPO",
                              name="my-lander", obs_norm=None)
    assert plan["obs_norm"] is None and plan["convert"] is None
    assert (plan["env"], plan["algo"], plan["name"]) == ("LunarLanderContinuous-v3", "ppo", "my-lander")
    ddqn = resolve_submission("zoo:ddqn-LunarLanderContinuous-v3", env=None, algo="naf", name=None, obs_norm=None)
    assert ddqn["algo"] == "ddqn"


@pytest.mark.parametrize("flags, match", [
    ({"env": "Walker2d-v5"}, "--env Walker2d-v5 disagrees with zoo:ppo-Hopper-v5, an agent of Hopper-v5"),
    ({"algo": "sac"}, "--algo sac disagrees with zoo:ppo-Hopper-v5, a ppo agent"),
])
def test_flags_that_disagree_with_the_card_are_refused(flags, match) -> None:
    kw = {"env": None, "algo": None, "name": None, "obs_norm": None, **flags}
    with pytest.raises(UserError, match=match):
        resolve_submission("zoo:ppo-Hopper-v5", **kw)


def test_a_model_file_still_needs_env_algo_and_name() -> None:
    with pytest.raises(UserError, match="--algo, --name required for a model file"):
        resolve_submission("model.zip", env="Hopper-v5", algo=None, name=None, obs_norm=None)
    plan = resolve_submission("model.zip", env="Hopper-v5", algo="ppo", name="x", obs_norm="s.npz")
    assert plan["model"] == Path("model.zip") and plan["obs_norm"] == Path("s.npz") and plan["zoo"] is None


@pytest.mark.parametrize("name, close", [
    ("ppo-Hoper-v5", "close names: zoo:ppo-Hopper-v5"),
    ("ppo-hopper", "close names: zoo:ppo-Hopper-v5"),
    ("zzz", "the zoo has zoo:ddqn-BipedalWalker-v3"),
])
def test_a_wrong_zoo_name_is_one_line_listing_close_names(name, close, capsys) -> None:
    err = _one_line_exit_2(["leaderboard", "submit", f"zoo:{name}", "--dry-run"], capsys)
    assert f"no zoo agent named {name!r}" in err and close in err and "robust-rl zoo list" in err


def test_dry_run_prints_the_plan_and_submits_nothing(tmp_path: Path, monkeypatch, capsys) -> None:
    import robust_rl.leaderboard.submit as submit_module

    def refuse(*a, **k):
        raise AssertionError("--dry-run must not submit")

    monkeypatch.setattr(submit_module, "submit", refuse)
    assert main(["leaderboard", "submit", "zoo:ppo-Hopper-v5", "--dry-run", "--quick",
                 "--work-dir", str(tmp_path / "w")]) == 0
    out = capsys.readouterr().out
    assert "robust_rl/agents/zoo/ppo-Hopper-v5/model.zip" in out and "'ppo-Hopper-v5'" in out
    assert "env Hopper-v5, algo ppo" in out and "quick" in out
    assert f"{tmp_path / 'w' / 'zoo-stats' / 'ppo-Hopper-v5.npz'}" in out
    assert sha256_file(ZOO_DIR / "ppo-Hopper-v5" / "model.zip")[:12] in out
    assert not (tmp_path / "w").exists()  # a dry run writes nothing


def test_submit_zoo_name_hands_submit_the_zoo_model_and_the_boards_statistics(tmp_path: Path, monkeypatch,
                                                                            capsys) -> None:
    """The statistics converted from the zoo's vecnormalize.pkl are, byte for byte, the ones the committed
    ppo-Hopper-v5 entry was measured with (its obs_norm_sha256)."""
    import robust_rl.leaderboard.submit as submit_module

    seen = {}

    def fake_submit(model, **kw):
        seen.update(model=model, **kw)
        path = tmp_path / "entry.json"
        path.write_text(json.dumps({"track": "Hopper-v5__action-l2l2-h5", "name": kw["name"], "quick": True,
                                    "clean": {"mean": 1.0}, "robust_auc": {"mean": 0.5, "ci95": [0.4, 0.6]},
                                    "flags": []}))
        return path

    monkeypatch.setattr(submit_module, "submit", fake_submit)
    work = tmp_path / "work"
    assert main(["leaderboard", "submit", "zoo:ppo-Hopper-v5", "--quick", "--work-dir", str(work)]) == 0
    out = capsys.readouterr()
    assert "unpickles" not in out.err  # the stranger's-file warning is not for the zoo's own, checked file
    assert "sha256 checked against its card" in out.out
    assert seen["model"] == ZOO_DIR / "ppo-Hopper-v5" / "model.zip"
    assert (seen["env_id"], seen["algo"], seen["name"], seen["quick"]) == ("Hopper-v5", "ppo", "ppo-Hopper-v5", True)
    stats = seen["obs_norm"]
    assert stats == work / "zoo-stats" / "ppo-Hopper-v5.npz" and stats.is_file()
    assert read_obs_stats(stats, (11,))["reward_std"] is not None
    assert sha256_file(stats) == json.loads(HOPPER_ENTRY.read_text())["obs_norm_sha256"]


def test_a_zoo_file_that_changed_is_refused_before_anything_runs(tmp_path: Path, monkeypatch, capsys) -> None:
    import shutil

    import robust_rl.agents.zoo as zoo

    fake = tmp_path / "zoo"
    shutil.copytree(ZOO_DIR / "ppo-Hopper-v5", fake / "ppo-Hopper-v5")
    with open(fake / "ppo-Hopper-v5" / "vecnormalize.pkl", "ab") as fh:
        fh.write(b"\0")
    monkeypatch.setattr(zoo, "ZOO_DIR", fake)
    err = _one_line_exit_2(["leaderboard", "submit", "zoo:ppo-Hopper-v5", "--dry-run"], capsys)
    assert "vecnormalize.pkl does not match its card" in err
