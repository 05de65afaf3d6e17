"""``robust-rl attack --exp-id N``: an rl-baselines3-zoo logs folder's run ``logs/<algo>/<EnvId>_<N>/`` picked
through the CLI's own parsing and loader. Synthetic folders with tiny, untrained SB3 models."""

from __future__ import annotations

from pathlib import Path

import pytest

from robust_rl.cli import build_parser, main
from robust_rl.cli._measured import load_victim

ENV = "Pendulum-v1"


def _run(logs: Path, n: int, seed: int) -> None:
    """logs/ppo/Pendulum-v1_<n>/ with a tiny PPO of ``seed`` and rl_zoo3's args.yml / config.yml."""
    import yaml
    from stable_baselines3 import PPO

    run = logs / "ppo" / f"{ENV}_{n}"
    (run / ENV).mkdir(parents=True)
    PPO("MlpPolicy", ENV, policy_kwargs={"net_arch": [8]}, n_steps=64, batch_size=64, seed=seed,
        device="cpu").save(run / f"{ENV}.zip")
    (run / ENV / "config.yml").write_text(yaml.dump({"n_envs": 1, "normalize": False, "policy": "MlpPolicy"}))
    (run / ENV / "args.yml").write_text(yaml.dump({"algo": "ppo", "env": ENV, "env_kwargs": None, "seed": seed}))


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("rlzoo_cli") / "logs"
    _run(root, 1, seed=1)
    _run(root, 2, seed=2)
    return root


def _victim(logs: Path, *extra: str):
    args = build_parser().parse_args(["attack", "--agent", str(logs), "--algo", "ppo", "--env", ENV, *extra])
    return load_victim(args)


def _weights(victim):
    from torch.nn.utils import parameters_to_vector

    return parameters_to_vector(victim.model.policy.parameters()).detach()


def test_exp_id_picks_the_run_through_the_cli_loader(logs: Path) -> None:
    one, two = _victim(logs, "--exp-id", "1"), _victim(logs, "--exp-id", "2")
    assert one.path == logs / "ppo" / f"{ENV}_1" / f"{ENV}.zip"
    assert two.path == logs / "ppo" / f"{ENV}_2" / f"{ENV}.zip"
    assert not (_weights(one) == _weights(two)).all()  # two different models, not one loaded twice
    assert _victim(logs, "--exp-id", "0").path == two.path == _victim(logs).path  # 0 or none: the latest


def test_attack_runs_the_chosen_experiment(logs: Path, capsys) -> None:
    code = main(["attack", "--agent", str(logs), "--algo", "ppo", "--env", ENV, "--exp-id", "1",
                 "--attack", "none", "--episodes", "1", "--no-progress"])
    assert code == 0
    assert f"{ENV}_1" in capsys.readouterr().out


@pytest.mark.parametrize(("exp_id", "match"), [("7", "has no experiment 7 of Pendulum-v1 (experiments there: 1, 2)"),
                                               ("-1", "must be a whole number >= 0")])
def test_a_missing_or_bad_exp_id_is_one_line_and_exit_2(logs: Path, capsys, exp_id: str, match: str) -> None:
    code = main(["attack", "--agent", str(logs), "--algo", "ppo", "--env", ENV, "--exp-id", exp_id,
                 "--attack", "none", "--episodes", "1", "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2
    assert match in err and err.count("\n") == 1 and "Traceback" not in err


def test_exp_id_on_a_model_file_is_refused_in_one_line(logs: Path, capsys) -> None:
    code = main(["attack", "--agent", str(logs / "ppo" / f"{ENV}_1" / f"{ENV}.zip"), "--exp-id", "1",
                 "--attack", "none", "--episodes", "1", "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and "picks a run in an rl-zoo logs folder" in err and err.count("\n") == 1
