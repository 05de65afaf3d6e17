"""Commands that say what they measured: the observation statistics applied (and a loud warning when they look
missing), the nominal baseline beside every attack, one rule for the per-step budget, progress bars on slow
steps, tables that fit 80 columns, --env-kwargs / --gym-packages, sb3-contrib agents, train's closing summary."""

from __future__ import annotations

import json
import shutil

import pytest

from robust_rl.agents.zoo import ZOO_DIR
from robust_rl.cli import main

HOPPER = ZOO_DIR / "ppo-Hopper-v5"
LUNAR_PPO = ZOO_DIR / "ppo-LunarLanderContinuous-v3"


def _attack(agent, env, *extra):
    return ["attack", "--agent", str(agent), "--env", env, "--episodes", "1", "--no-progress", *extra]


# -- item 2: never a silently wrong number ----------------------------------------------------------------------


def test_hopper_zip_alone_warns_loudly_and_names_the_fix(tmp_path, capsys):
    model = tmp_path / "my_model.zip"
    shutil.copy(HOPPER / "model.zip", model)
    out = tmp_path / "r.json"
    assert main(_attack(model, "Hopper-v5", "--attack", "none", "--json", str(out))) == 0
    captured = capsys.readouterr()
    assert "observation statistics: none" in captured.out
    assert "WARNING" in captured.err and "looks trained on normalised observations" in captured.err
    assert "vec_normalize.pkl" in captured.err and "--vecnormalize FILE" in captured.err
    assert "WITHOUT observation statistics" in captured.err  # repeated after the table
    data = json.loads(out.read_text())
    assert data["config"]["obs_stats"] is None and data["mean_return"] < 1000  # the wrong number, now not silent


def test_hopper_with_vec_normalize_pkl_beside_it_applies_them(tmp_path, capsys):
    model = tmp_path / "my_model.zip"
    shutil.copy(HOPPER / "model.zip", model)
    shutil.copy(HOPPER / "vecnormalize.pkl", tmp_path / "vec_normalize.pkl")  # the Hub's spelling
    out = tmp_path / "r.json"
    assert main(_attack(model, "Hopper-v5", "--attack", "none", "--json", str(out))) == 0
    captured = capsys.readouterr()
    assert f"observation statistics: {tmp_path / 'vec_normalize.pkl'}" in captured.out
    assert "WARNING" not in captured.err
    data = json.loads(out.read_text())
    assert data["config"]["obs_stats"] == str(tmp_path / "vec_normalize.pkl") and data["mean_return"] > 3000


def test_vecnormalize_flag_and_two_different_spellings(tmp_path, capsys):
    from robust_rl.agents.loading import find_vecnormalize

    model = tmp_path / "m.zip"
    shutil.copy(HOPPER / "model.zip", model)
    stats = tmp_path / "elsewhere" / "stats.pkl"
    stats.parent.mkdir()
    shutil.copy(HOPPER / "vecnormalize.pkl", stats)
    assert main(_attack(model, "Hopper-v5", "--attack", "none", "--vecnormalize", str(stats))) == 0
    captured = capsys.readouterr()
    assert f"observation statistics: {stats}" in captured.out and "WARNING" not in captured.err
    shutil.copy(HOPPER / "vecnormalize.pkl", tmp_path / "vecnormalize.pkl")
    shutil.copy(HOPPER / "vecnormalize.pkl", tmp_path / "vec_normalize.pkl")
    assert find_vecnormalize(model) == tmp_path / "vecnormalize.pkl"  # the same file twice: fine
    (tmp_path / "vec_normalize.pkl").write_bytes(b"other")
    assert main(_attack(model, "Hopper-v5", "--attack", "none")) == 2
    err = capsys.readouterr().err.strip()
    assert "differ" in err and "\n" not in err


def test_unnormalised_lunarlander_ppo_does_not_warn(tmp_path, capsys):
    model = tmp_path / "lander.zip"
    shutil.copy(LUNAR_PPO / "model.zip", model)
    assert main(_attack(model, "LunarLanderContinuous-v3", "--attack", "none")) == 0
    captured = capsys.readouterr()
    assert "observation statistics: none" in captured.out and "WARNING" not in captured.err
    assert main(_attack("zoo:ppo-LunarLanderContinuous-v3", "LunarLanderContinuous-v3", "--attack", "none")) == 0
    captured = capsys.readouterr()
    assert "observation statistics: none" in captured.out and "WARNING" not in captured.err


def test_the_normalisation_signal_is_right_on_every_zoo_agent():
    """The decision ``load_agent`` warns on, for each zoo agent loaded without its statistics: normalised iff its
    zoo folder has a vecnormalize.pkl (benchmarks/obs_norm_signal.py measures both signals and their margin)."""
    from robust_rl.agents.norm_check import JUMP_THRESHOLD, normalisation_evidence, training_state_says
    from robust_rl.agents.registry import algo_class
    from robust_rl.agents.zoo import zoo_names

    names = zoo_names()
    assert len(names) >= 15
    for name in names:
        card = json.loads((ZOO_DIR / name / "card.json").read_text())
        model = algo_class(card["algo"]).load(ZOO_DIR / name / "model.zip", device="cpu")
        has_stats = (ZOO_DIR / name / "vecnormalize.pkl").is_file()
        evidence = normalisation_evidence(model, card["env_id"])
        assert evidence["normalised"] is has_stats, (name, evidence)
        if card["algo"] == "ppo":  # on-policy: SB3's training state alone decides, exactly
            assert training_state_says(model) is has_stats and evidence["signal"] == "training state"
        else:  # off-policy (NAF): the one-step jump between its saved observations, well under the threshold
            assert evidence["signal"] == "one-step jump"
            assert evidence["jump"] < JUMP_THRESHOLD / 1.5, (name, evidence)


@pytest.mark.parametrize("normalised", [True, False])
def test_off_policy_zip_trained_under_vecnormalize_warns(tmp_path, capsys, normalised):
    """SAC's training state: under VecNormalize its last observation is normalised, beside its raw twin; without,
    the two are one env step apart. Only the first warns."""
    import gymnasium as gym
    from stable_baselines3 import SAC
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    env = DummyVecEnv([lambda: gym.make("LunarLanderContinuous-v3")])
    if normalised:
        env = VecNormalize(env, norm_reward=False)
    model = SAC("MlpPolicy", env, seed=0, device="cpu", learning_starts=10**6, buffer_size=500,
                policy_kwargs={"net_arch": [8]})
    model.learn(300)
    model.save(tmp_path / "sac.zip")
    assert main(_attack(tmp_path / "sac.zip", "LunarLanderContinuous-v3", "--attack", "none")) == 0
    err = capsys.readouterr().err
    assert ("looks trained on normalised observations" in err) is normalised


# -- item 3: attack shows the baseline ---------------------------------------------------------------------------


def test_attack_prints_and_writes_the_nominal_return_on_the_same_seeds(tiny_models, tmp_path, capsys):
    agent = tiny_models("ppo", "Pendulum-v1")
    base = ["attack", "--agent", str(agent), "--env", "Pendulum-v1", "--episodes", "2", "--no-progress"]
    clean, attacked = tmp_path / "n.json", tmp_path / "a.json"
    assert main([*base, "--attack", "none", "--json", str(clean)]) == 0
    assert main([*base, "--attack", "las", "--budget", "2", "--steps", "2", "--json", str(attacked)]) == 0
    text = capsys.readouterr().out
    assert "nominal" in text and "change" in text
    n, a = json.loads(clean.read_text()), json.loads(attacked.read_text())
    assert set(a) >= {"mean_return", "episodes", "config", "nominal_mean_return", "change"}
    assert a["nominal_mean_return"] == pytest.approx(n["mean_return"])
    assert a["change"] == pytest.approx(a["mean_return"] - n["mean_return"])
    for ep, clean_ep in zip(a["episodes"], n["episodes"], strict=True):
        assert ep["seed"] == clean_ep["seed"] and ep["nominal_return"] == pytest.approx(clean_ep["return"])
        assert ep["change"] == pytest.approx(ep["return"] - clean_ep["return"])


def test_worst_case_shows_the_baseline_too(tiny_models, tmp_path, capsys):
    threat = tmp_path / "t.yaml"
    threat.write_text("horizon: 4\nsuite: {random: {}, las: {steps: 2}}\n")
    out = tmp_path / "w.json"
    assert main(["attack", "--agent", str(tiny_models("ppo", "Pendulum-v1")), "--env", "Pendulum-v1", "--episodes",
                 "2", "--no-progress", "--threat", str(threat), "--attack", "worst", "--budget", "1", "--json",
                 str(out)]) == 0
    assert "nominal" in capsys.readouterr().out
    data = json.loads(out.read_text())
    assert set(data) >= {"mean_return", "episodes", "config", "attacks", "nominal_mean_return", "change"}
    assert all("nominal_return" in ep for ep in data["episodes"])
    assert data["config"]["per_step_budget"] == pytest.approx(0.5)  # B / sqrt(4)


# -- item 4: one rule for the per-step budget -------------------------------------------------------------------


@pytest.mark.parametrize("attack", ["mas", "random"])
def test_budget_means_the_window_budget_whatever_the_flags(tiny_models, tmp_path, capsys, attack):
    agent = tiny_models("ppo", "Pendulum-v1")
    base = _attack(agent, "Pendulum-v1", "--attack", attack, "--budget", "4", "--steps", "2")
    runs = {"plain": [], "horizon 5": ["--horizon", "5"], "threat": ["--threat", "action-l2l2-h5"],
            "l1": ["--temporal", "l1"], "horizon 4": ["--horizon", "4"]}
    b = {}
    for label, extra in runs.items():
        out = tmp_path / f"{label}.json"
        assert main([*base, *extra, "--json", str(out)]) == 0
        data = json.loads(out.read_text())
        b[label] = data["config"]["attack"]["budget"]
        assert data["config"]["window_budget"] == 4.0
        assert f"b={b[label]:.4g}" in capsys.readouterr().out  # the derived b is printed
    assert b["plain"] == pytest.approx(4 / 5 ** 0.5) and b["horizon 5"] == b["plain"] == b["threat"]
    assert b["l1"] == pytest.approx(4 / 5) and b["horizon 4"] == pytest.approx(2.0)


def test_budget_help_states_the_rule(capsys):
    assert main(["attack", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "the window budget B, whatever the attack and flags" in text and "B/√H" in text


# -- item 5: progress bars --------------------------------------------------------------------------------------


def test_progress_bars_on_the_universal_fit_and_the_worst_case(tiny_models, tmp_path, capsys):
    threat = tmp_path / "t.yaml"
    threat.write_text("horizon: 2\nsuite: {random: {}, universal: {population: 3, iterations: 2, "
                      "fit_max_steps: 5}}\n")
    base = ["attack", "--agent", str(tiny_models("ppo", "Pendulum-v1")), "--env", "Pendulum-v1", "--episodes", "1",
            "--threat", str(threat), "--attack", "worst", "--budget", "1"]
    assert main(base) == 0
    err = capsys.readouterr().err
    assert "fitting universal" in err and "worst case" in err and "episodes" in err
    assert main([*base, "--no-progress"]) == 0
    assert capsys.readouterr().err == ""


# -- item 10: SB3 / rl-zoo users ----------------------------------------------------------------------------------


def test_env_kwargs_reach_the_env(tiny_models, tmp_path, capsys):
    agent = tiny_models("ppo", "Pendulum-v1")
    plain, heavy = tmp_path / "p.json", tmp_path / "g.json"
    assert main(_attack(agent, "Pendulum-v1", "--attack", "none", "--json", str(plain))) == 0
    assert main(_attack(agent, "Pendulum-v1", "--attack", "mas", "--budget", "1", "--steps", "1", "--env-kwargs",
                        "g=2.5", "--json", str(heavy))) == 0
    data = json.loads(heavy.read_text())
    assert data["config"]["env_kwargs"] == {"g": 2.5}
    assert data["nominal_mean_return"] != pytest.approx(json.loads(plain.read_text())["mean_return"])
    capsys.readouterr()
    for bad, msg in ((["--env-kwargs", "nope=1"], "not an option of Pendulum-v1"),
                     (["--env-kwargs", "g"], "write KEY=VALUE"),
                     (["--env-kwargs", "max_episode_steps=5"], "time limit")):
        assert main(_attack(agent, "Pendulum-v1", "--attack", "none", *bad)) == 2
        err = capsys.readouterr().err.strip()
        assert msg in err and "\n" not in err


def test_gym_packages_register_custom_envs_here_and_in_env_servers(tiny_models, tmp_path, monkeypatch, capsys):
    pkg = tmp_path / "rrl_custom_envs_for_test"
    pkg.mkdir()
    (pkg / "__init__.py").write_text(
        "import gymnasium as gym\n"
        "gym.register('RrlCustomPendulum-v0', entry_point='gymnasium.envs.classic_control.pendulum:PendulumEnv', "
        "max_episode_steps=30)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    from robust_rl.envs import registry

    # the module is importable during this test only: leave no trace of it for the env servers of later tests
    monkeypatch.setattr(registry, "GYM_PACKAGES", list(registry.GYM_PACKAGES))
    agent = tiny_models("ppo", "Pendulum-v1")
    out = tmp_path / "r.json"
    # a non-MuJoCo env id: its snapshots come from a forked env server, which must import the package too
    assert main(_attack(agent, "RrlCustomPendulum-v0", "--gym-packages", "rrl_custom_envs_for_test", "--attack",
                        "las", "--budget", "1", "--steps", "1", "--horizon", "2", "--json", str(out))) == 0
    assert json.loads(out.read_text())["episodes"][0]["length"] == 30
    capsys.readouterr()
    assert main(_attack(agent, "Pendulum-v1", "--gym-packages", "no_such_module_xyz", "--attack", "none")) == 2
    err = capsys.readouterr().err.strip()
    assert "cannot import 'no_such_module_xyz'" in err and "\n" not in err


def _contrib_model(cls_name: str, path, policy="MlpPolicy", **kwargs):
    import gymnasium as gym
    import sb3_contrib

    env = gym.make("Pendulum-v1")
    model = getattr(sb3_contrib, cls_name)(policy, env, seed=0, device="cpu", **kwargs)
    model.save(path)
    env.close()
    return path


@pytest.mark.parametrize("cls_name,algo,kwargs", [
    ("TQC", "tqc", {"policy_kwargs": {"net_arch": [8], "n_quantiles": 5}, "learning_starts": 0, "buffer_size": 100}),
    ("TRPO", "trpo", {"policy_kwargs": {"net_arch": [8]}}),
    ("CrossQ", "crossq", {"policy_kwargs": {"net_arch": [8]}, "learning_starts": 0, "buffer_size": 100}),
])
def test_sb3_contrib_agents_load_and_are_attacked(tmp_path, capsys, cls_name, algo, kwargs):
    from robust_rl.agents import load_agent
    from robust_rl.agents.loading import guess_algo

    path = _contrib_model(cls_name, tmp_path / f"{algo}.zip", **kwargs)
    assert guess_algo(path) == algo
    victim = load_agent(path, env_id="Pendulum-v1")
    assert victim.algo == algo
    out = tmp_path / "r.json"
    assert main(_attack(path, "Pendulum-v1", "--attack", "las", "--budget", "1", "--steps", "2", "--horizon", "2",
                        "--json", str(out))) == 0
    data = json.loads(out.read_text())
    assert data["config"]["algo"] == algo and data["episodes"][0]["max_window_norm"] <= 1 + 1e-9
    assert main(_attack(path, "Pendulum-v1", "--algo", algo, "--attack", "mas", "--budget", "1", "--steps", "1")) == 0


def test_recurrent_ppo_is_refused_in_one_line_saying_why(tmp_path, capsys):
    path = _contrib_model("RecurrentPPO", tmp_path / "lstm.zip", policy="MlpLstmPolicy",
                          policy_kwargs={"net_arch": [8], "lstm_hidden_size": 8}, n_steps=16, batch_size=16)
    for extra in ([], ["--algo", "ppo_lstm"], ["--algo", "RecurrentPPO"]):
        assert main(_attack(path, "Pendulum-v1", *extra, "--attack", "none")) == 2
        err = capsys.readouterr().err.strip()
        assert "RecurrentPPO" in err and "LSTM" in err and "\n" not in err


# -- item 6: tables fit the terminal ------------------------------------------------------------------------------


def _fits_80(text: str) -> None:
    lines = text.splitlines()
    assert lines and max(len(line) for line in lines) <= 80, max(lines, key=len)
    assert "…" not in text  # nothing cut with an ellipsis


def test_zoo_and_leaderboard_lists_fit_80_columns_without_cutting_names(monkeypatch, capsys):
    from pathlib import Path

    from robust_rl.agents.zoo import zoo_names

    monkeypatch.setenv("COLUMNS", "80")
    assert main(["zoo", "list"]) == 0
    text = capsys.readouterr().out
    _fits_80(text)
    assert all(name in text for name in zoo_names()) and "not shown at 80 columns" in text
    root = Path(__file__).resolve().parents[1] / "results" / "leaderboard"
    assert main(["leaderboard", "list", "--root", str(root)]) == 0
    text = capsys.readouterr().out
    _fits_80(text)
    from robust_rl.leaderboard.entry import find_entries

    names = {e["name"] for _, e in find_entries(root)}
    assert names and all(name in text for name in names)
    monkeypatch.setenv("COLUMNS", "250")
    assert main(["zoo", "list"]) == 0
    assert "not shown" not in capsys.readouterr().out  # a wide terminal gets every column


def test_attack_and_worst_case_tables_fit_80_columns(tiny_models, monkeypatch, capsys):
    from robust_rl.cli._tables import print_worst
    from robust_rl.eval.result import EvalResult
    from robust_rl.eval.worst_case import WorstCaseResult

    monkeypatch.setenv("COLUMNS", "80")
    assert main(_attack(tiny_models("ppo", "Pendulum-v1"), "Pendulum-v1", "--attack", "las", "--budget", "1",
                        "--steps", "1", "--episodes", "3")) == 0
    text = capsys.readouterr().out
    _fits_80(text)
    seeds = [2_000_000_000 + k for k in range(3)]

    def result(name, base):
        rec = [{"episode": i, "seed": s, "return": base - 10.0 * i, "length": 1000} for i, s in enumerate(seeds)]
        return EvalResult(records=rec, config={"attack": {"attack": name}})

    names = ("random", "mas", "las", "universal", "plan", "learned")
    wc = WorstCaseResult({n: result(n, -1000.0 - k) for k, n in enumerate(names)}, config={"seed": 0})
    print_worst(wc, title="ppo-robust-LunarLanderContinuous-v3 on LunarLanderContinuous-v3 — worst case",
                nominal=result("none", 250.0))
    text = capsys.readouterr().out
    _fits_80(text)
    header = "".join(text.split())
    assert all(str(s) in text for s in seeds) and all(n in header for n in names)
    assert "ppo-robust-LunarLanderContinuous-v3" in "".join(text.split())


def test_train_ends_with_a_short_evaluation(tmp_path, capsys):
    import yaml

    recipe = tmp_path / "ppo.yaml"
    recipe.write_text(yaml.safe_dump({"Pendulum-v1": {
        "policy": "MlpPolicy", "n_timesteps": 128, "n_envs": 1, "n_steps": 64, "batch_size": 64, "n_epochs": 1,
        "normalize": True, "eval_freq": 10_000, "eval_episodes": 1, "checkpoint_freq": 10_000,
        "policy_kwargs": {"net_arch": {"pi": [8], "vf": [8]}}}}))
    assert main(["train", str(recipe), "--env", "Pendulum-v1", "--out", str(tmp_path / "runs"), "--no-progress",
                 "--eval-episodes", "2"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    run = tmp_path / "runs" / "ppo-Pendulum-v1-s0"
    assert lines[-1] == str(run)  # the run folder stays the last line
    summary = lines[-2]
    assert summary.startswith("evaluation: 2 episodes of the final model on Pendulum-v1") and "return" in summary
    assert f"observation statistics: {run / 'vecnormalize.pkl'}" in summary
    out = tmp_path / "r.json"  # the numbers are those of `attack --attack none` on the run
    assert main(["attack", "--agent", str(run), "--env", "Pendulum-v1", "--attack", "none", "--episodes", "2",
                 "--no-progress", "--json", str(out)]) == 0
    assert f"return {json.loads(out.read_text())['mean_return']:.1f}" in summary
