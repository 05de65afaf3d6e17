"""Memory agents (they see the previous executed action) on the leaderboard: safe loading with ``prev_action``,
the two one-line refusals, the flag in every cell and its cache key, the entry's ``prev_action: true``, verify,
and the site's marker.

A tiny PPO (``net_arch=[8]``, 128 steps) trained on ``PrevActionEnv(LunarLanderContinuous-v3)`` under
VecNormalize is the memory agent; the zoo's plain LunarLander PPO is the plain one. Submissions run with a
stand-in for the sandboxed cell (what is tested is what the cells are given and what the entry records), except
one real 1-episode clean cell through the sandbox.
"""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from robust_rl.errors import UserError
from robust_rl.io import atomic_write
from robust_rl.leaderboard import protocol as P

ROOT = Path(__file__).resolve().parents[1]
BOARD = ROOT / "results" / "leaderboard"
LLC = "LunarLanderContinuous-v3"
PLAIN = ROOT / "robust_rl" / "agents" / "zoo" / "ppo-LunarLanderContinuous-v3" / "model.zip"
COMMITTED = BOARD / f"{LLC}__action-l2l2-h5" / "ppo-LunarLanderContinuous-v3.json"


@pytest.fixture(scope="module")
def memory_run(tmp_path_factory) -> Path:
    """A robust_rl-style run folder of a tiny memory PPO: model.zip, vecnormalize.pkl (over the widened
    observation), config.yaml saying prev_action: true, and stats.npz converted from the pickle."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    from robust_rl.envs.prev_action import PrevActionEnv
    from robust_rl.security import convert_stats

    run = tmp_path_factory.mktemp("memory-run")
    venv = VecNormalize(make_vec_env(LLC, n_envs=1, seed=0, wrapper_class=PrevActionEnv), norm_reward=False)
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=32, n_epochs=1, seed=0, device="cpu",
                policy_kwargs={"net_arch": [8]})
    model.learn(128)
    model.save(run / "model.zip")
    venv.save(str(run / "vecnormalize.pkl"))
    venv.close()
    (run / "config.yaml").write_text(yaml.safe_dump({"hyperparameters": {"prev_action": True}}))
    with contextlib.redirect_stderr(io.StringIO()):  # the unpickling warning: this pickle is our own
        convert_stats(run / "vecnormalize.pkl", run / "stats.npz")
    return run


def _untrusted(run: Path, **kw):
    from robust_rl.security import load_untrusted

    return load_untrusted(run / "model.zip", env_id=LLC, algo="ppo", obs_norm=run / "stats.npz", **kw)


def _wrapped_observations(victim, n: int = 40) -> np.ndarray:
    """Observations of the victim's own (wrapped) env, stepped with perturbed actions so the appended action
    columns are not the policy's own."""
    env = victim.make_env(LLC)
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    rows = []
    for _ in range(n):
        rows.append(obs)
        action = victim.act(obs[None], deterministic=True)[0] + rng.normal(0.0, 0.5, 2)
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            obs, _ = env.reset(seed=4)
    env.close()
    return np.array(rows)


# -- load_untrusted(prev_action=True) -------------------------------------------------------------------------
def test_untrusted_memory_zip_acts_as_the_trusted_run_folder(memory_run) -> None:
    from robust_rl.agents import load_agent
    from robust_rl.envs.prev_action import PrevActionPipeline

    safe = _untrusted(memory_run, prev_action=True)
    trusted = load_agent(memory_run / "model.zip", "ppo")
    assert isinstance(safe.obs_pipeline, PrevActionPipeline) and isinstance(trusted.obs_pipeline, PrevActionPipeline)
    assert safe.model.observation_space.shape == (10,) and safe.normalizer.mean.shape == (10,)
    obs = _wrapped_observations(safe)
    assert obs.shape == (40, 10) and np.abs(obs[1:, 8:]).max() > 0  # the previous action is in the observation
    np.testing.assert_allclose(safe.act(obs, deterministic=True), trusted.act(obs, deterministic=True),
                               rtol=0, atol=1e-6)


def test_a_memory_zip_without_the_flag_is_one_line_naming_it(memory_run) -> None:
    with pytest.raises(UserError, match=r"shape \(10,\).*\(8,\) plus its 2 action dims.*pass --prev-action") as info:
        _untrusted(memory_run)
    assert "\n" not in str(info.value)


def test_a_plain_zip_with_the_flag_is_one_line_naming_it() -> None:
    from robust_rl.security import load_untrusted

    with pytest.raises(UserError, match=r"shape \(8,\).*not a memory agent.*drop --prev-action") as info:
        load_untrusted(PLAIN, env_id=LLC, algo="ppo", prev_action=True)
    assert "\n" not in str(info.value)
    assert load_untrusted(PLAIN, env_id=LLC, algo="ppo").obs_pipeline is None  # without it: as before


def test_statistics_of_the_unwidened_observation_are_refused_for_a_memory_agent(memory_run, tmp_path) -> None:
    data = dict(np.load(memory_run / "stats.npz"))
    np.savez(tmp_path / "narrow.npz", **{**data, "mean": data["mean"][:8], "var": data["var"][:8]})
    from robust_rl.security import load_untrusted

    with pytest.raises(ValueError, match=r"\(10,\)"):
        load_untrusted(memory_run / "model.zip", env_id=LLC, algo="ppo", obs_norm=tmp_path / "narrow.npz",
                       prev_action=True)


def test_a_clean_cell_in_the_sandbox_runs_the_memory_agent_wrapped(memory_run, tmp_path) -> None:
    from robust_rl.agents import load_agent
    from robust_rl.eval.evaluate import evaluate
    from robust_rl.leaderboard.submit import run_protocol_cell

    cell = {"cell": "clean", "kind": "clean", "model": str(memory_run / "model.zip"), "env_id": LLC, "algo": "ppo",
            "name": "m", "obs_norm": str(memory_run / "stats.npz"), "quick": True, "protocol_version": "4",
            "episodes": 1, "seed": 0, "prev_action": True}
    run_protocol_cell(cell, str(tmp_path))
    res = json.loads((tmp_path / "cells" / "clean.json").read_text())["result"]
    trusted = evaluate(load_agent(memory_run / "model.zip", "ppo"), LLC, None, episodes=1, seed=0, deterministic=True)
    assert res["returns"] == [float(r["return"]) for r in trusted.records]


def test_submit_of_a_memory_zip_without_the_flag_exits_2_in_one_line(memory_run, tmp_path, capsys) -> None:
    from robust_rl.cli import main

    code = main(["leaderboard", "submit", str(memory_run / "model.zip"), "--env", LLC, "--algo", "ppo", "--name", "m",
                 "--obs-norm", str(memory_run / "stats.npz"), "--quick", "--out", str(tmp_path / "board"),
                 "--work-dir", str(tmp_path / "w")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "--prev-action" in err, err


# -- the flag in every cell, the cache key, the entry ---------------------------------------------------------
def _fake_cell(seen: list):
    """A stand-in for the sandboxed cell that records each cell's configuration and returns fixed numbers."""
    def run(cell, out_dir):
        seen.append(dict(cell))
        seeds = P.protocol_seeds(quick=cell["quick"])
        if cell["kind"] == "adversary":
            result = {"adversary": cell["adversary"], "wall_s": 0.0, "cpu_s": 0.0}
        elif cell["kind"] == "clean":
            result = {"seeds": seeds["clean"], "returns": [float(100 + i) for i in range(len(seeds["clean"]))]}
        else:
            n = cell["episodes"]
            result = {"seeds": seeds["attack"][:n], "configs": {},
                      "attacks": {a: [float(80 - 10 * k - cell["budget"] * 7 + i) for i in range(n)]
                                  for k, a in enumerate(cell["attacks"])}}
        atomic_write(Path(out_dir) / "cells" / f"{cell['cell']}.json",
                     json.dumps({"config": cell, "result": result, "wall_s": 0.0}), mkdir=True)
        return {"cell": cell["cell"], "wall_s": 0.0}

    return run


@pytest.fixture
def fake_cells(monkeypatch) -> list:
    from robust_rl.leaderboard import submit as S

    seen: list = []
    monkeypatch.setattr(S, "run_protocol_cell", _fake_cell(seen))
    return seen


def _submit(model: Path, tmp_path: Path, name: str, obs_norm: Path | None = None, **kw) -> Path:
    from robust_rl.leaderboard.submit import submit

    return submit(model, env_id=LLC, algo="ppo", name=name, obs_norm=obs_norm, quick=True, out=tmp_path / "board",
                  work_dir=tmp_path / "work", **kw)


def test_every_cell_carries_the_flag_and_it_is_part_of_the_key(memory_run, tmp_path) -> None:
    from robust_rl.attacks.threat import load_threat
    from robust_rl.leaderboard.submit import plan_cells

    common = {"model": memory_run / "model.zip", "env_id": LLC, "algo": "ppo", "name": "m",
              "obs_norm": memory_run / "stats.npz", "threat": load_threat(P.DEFAULT_THREAT), "quick": True,
              "adversary_dir": tmp_path / "adv", "code": {"version": "x", "commit": "y"}}
    plain = [plan_cells(**common)[0], *plan_cells(**common)[1]]
    memory = [plan_cells(**common, prev_action=True)[0], *plan_cells(**common, prev_action=True)[1]]
    assert [c["prev_action"] for c in plain] == [False] * len(plain)
    assert [c["prev_action"] for c in memory] == [True] * len(memory)
    for a, b in zip(plain, memory, strict=True):  # the flag is the only difference, and it makes another cell
        assert a != b and {**a, "prev_action": True} == b


def test_a_cached_plain_cell_is_never_reused_for_a_memory_run(memory_run, tmp_path, fake_cells) -> None:
    model, stats = memory_run / "model.zip", memory_run / "stats.npz"
    plain = json.loads(_submit(model, tmp_path, "m", stats).read_text())
    n = len(fake_cells)
    assert "prev_action" not in plain and not any(c["prev_action"] for c in fake_cells)
    fake_cells.clear()
    _submit(model, tmp_path, "m", stats)
    assert fake_cells == []  # the same run: every cell cached
    memory = json.loads(_submit(model, tmp_path, "m", stats, prev_action=True).read_text())
    assert len(fake_cells) == n and all(c["prev_action"] is True for c in fake_cells)
    assert memory["prev_action"] is True
    fake_cells.clear()
    _submit(model, tmp_path, "m", stats)  # and back: the memory cells are not reused for a plain run
    assert len(fake_cells) == n and not any(c["prev_action"] for c in fake_cells)


def test_a_quick_memory_submission_records_it_and_verify_reruns_it_wrapped(memory_run, tmp_path, fake_cells) -> None:
    from robust_rl.cli import main
    from robust_rl.leaderboard import load_entry
    from robust_rl.leaderboard.submit import verify

    assert main(["leaderboard", "submit", str(memory_run / "model.zip"), "--env", LLC, "--algo", "ppo", "--name", "m",
                 "--obs-norm", str(memory_run / "stats.npz"), "--quick", "--prev-action",
                 "--out", str(tmp_path / "board"), "--work-dir", str(tmp_path / "w")]) == 0
    path = tmp_path / "board" / f"{LLC}__action-l2l2-h5" / "m.json"
    entry = load_entry(path)
    assert entry["prev_action"] is True and entry["quick"]
    assert fake_cells and all(c["prev_action"] is True for c in fake_cells)
    fake_cells.clear()
    res = verify(path, model=memory_run / "model.zip", obs_norm=memory_run / "stats.npz", work_dir=tmp_path / "w2")
    assert res["ok"]
    assert fake_cells and all(c["prev_action"] is True for c in fake_cells)  # re-run with the wrapper


def test_an_entry_with_prev_action_validates_and_one_without_is_unchanged() -> None:
    from robust_rl.leaderboard.entry import validate_entry
    from robust_rl.leaderboard.validate import check_entry_consistency

    text = COMMITTED.read_text()
    plain = json.loads(text)
    assert "prev_action" not in plain
    assert json.dumps(validate_entry(plain), indent=1) + "\n" == text  # the committed file, byte for byte
    memory = {**json.loads(text), "prev_action": True}
    validate_entry(memory)
    check_entry_consistency(memory)
    with pytest.raises(UserError, match="prev_action") as info:
        validate_entry({**json.loads(text), "prev_action": "yes"})
    assert "\n" not in str(info.value)


# -- the site and the lists -----------------------------------------------------------------------------------
def test_the_site_and_the_lists_mark_a_memory_agent(tmp_path, capsys) -> None:
    from robust_rl.cli import main
    from robust_rl.leaderboard.site import build_site, markdown_tables

    plain = json.loads(COMMITTED.read_text())
    memory = {**plain, "name": "m", "prev_action": True}
    track = tmp_path / "board" / plain["track"]
    track.mkdir(parents=True)
    (track / f"{plain['name']}.json").write_text(json.dumps(plain, indent=1) + "\n")
    (track / "m.json").write_text(json.dumps(memory, indent=1) + "\n")
    table = markdown_tables([plain, memory])
    assert "| m (memory) |" in table and f"| {plain['name']} |" in table
    assert main(["leaderboard", "list", "--root", str(tmp_path / "board")]) == 0
    out = capsys.readouterr().out
    assert "m (memory)" in out and f"{plain['name']} (memory)" not in out
    index = build_site(tmp_path / "board", tmp_path / "site")
    html = index.read_text()
    assert html.count('class="memory"') == 1 and ">memory</span>" in html
    page = (tmp_path / "site" / "tracks" / f"{plain['track']}.html").read_text()
    assert 'class="memory"' in page


def test_a_zoo_agent_whose_card_says_prev_action_gets_the_flag(memory_run, tmp_path, fake_cells, monkeypatch,
                                                               capsys) -> None:
    """``zoo:NAME`` of a memory agent: the flag comes from the agent's own files (here its run folder's
    config.yaml, read by ``says_prev_action`` as a card's would be), without --prev-action."""
    from robust_rl.cli import leaderboard as L
    from robust_rl.cli import main

    plan = {"model": memory_run / "model.zip", "env": LLC, "algo": "ppo", "name": "z",
            "obs_norm": memory_run / "stats.npz", "convert": None, "zoo": "z"}
    monkeypatch.setattr(L, "resolve_submission", lambda *a, **k: dict(plan))
    assert main(["leaderboard", "submit", "zoo:z", "--quick", "--dry-run"]) == 0
    assert "memory (prev_action)" in capsys.readouterr().out and fake_cells == []
    assert main(["leaderboard", "submit", "zoo:z", "--quick", "--out", str(tmp_path / "board"),
                 "--work-dir", str(tmp_path / "w")]) == 0
    entry = json.loads((tmp_path / "board" / f"{LLC}__action-l2l2-h5" / "z.json").read_text())
    assert entry["prev_action"] is True and all(c["prev_action"] is True for c in fake_cells)


def test_the_adversary_env_of_a_memory_agent_is_its_own_wrapped_env(memory_run) -> None:
    """The learned adversary's MDP steps the victim's own env: for a memory agent that env appends the previous
    executed action, so the adversary's observation is (obs + action) + nominal action + 2 budget features wide,
    and the victim is fed what it was trained on (a raw env would be refused in one line)."""
    from robust_rl.train.adversary_env import AdversaryEnv

    victim = _untrusted(memory_run, prev_action=True)
    env = AdversaryEnv(LLC, victim, budgets=(1.0,), horizon=5)
    obs, _ = env.reset(seed=0)
    assert env.env.observation_space.shape == (10,)  # 8 + the 2 action dims
    assert obs.shape == (10 + 2 + 2,)
    for _ in range(5):
        obs, _, terminated, truncated, _ = env.step(np.full(2, 0.5, np.float32))
        assert np.all(np.isfinite(obs))
        if terminated or truncated:
            break
