"""An rl-baselines3-zoo logs folder chosen by experiment id, as ``rl_zoo3.enjoy -f logs --algo --env --exp-id``:
``logs/<algo>/<EnvId>_<N>/``, with 0 (or none given) the latest experiment. Synthetic folders, tiny SB3 models."""

from __future__ import annotations

from collections import OrderedDict
from pathlib import Path

import numpy as np
import pytest
import yaml

from robust_rl.agents import load_agent
from robust_rl.agents.zoo_logs import is_zoo_logs, zoo_run_folder
from robust_rl.cli import main
from robust_rl.errors import UserError

ENV = "Pendulum-v1"


def _dump(path: Path, mapping) -> None:
    with open(path, "w") as fh:  # as rl_zoo3 writes config.yml / args.yml: yaml.dump of an OrderedDict
        yaml.dump(OrderedDict(mapping), fh)


def _run(logs: Path, n: int, *, seed: int, normalize: bool) -> Path:
    """logs/ppo/Pendulum-v1_<n>/ as rl_zoo3 lays it out, with a tiny (untrained) PPO of ``seed``."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    run = logs / "ppo" / f"{ENV}_{n}"
    params = run / ENV
    params.mkdir(parents=True)
    venv = make_vec_env(ENV, n_envs=1, seed=seed)
    env = VecNormalize(venv) if normalize else venv
    model = PPO("MlpPolicy", env, policy_kwargs={"net_arch": [8]}, n_steps=64, batch_size=64, seed=seed,
                device="cpu")
    model.save(run / f"{ENV}.zip")
    if normalize:
        env.obs_rms.mean[:] = [0.1 * n, -0.2, 0.3]  # statistics that say which run they came from
        env.save(str(params / "vecnormalize.pkl"))
    _dump(params / "config.yml", [("n_envs", 1), ("normalize", normalize), ("policy", "MlpPolicy")])
    _dump(params / "args.yml", [("algo", "ppo"), ("env", ENV), ("env_kwargs", None), ("seed", seed)])
    return run


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("rlzoo") / "logs"
    _run(root, 1, seed=1, normalize=False)
    _run(root, 3, seed=3, normalize=True)  # the latest: experiment ids need not be consecutive
    (root / "ppo" / "Hopper-v5_2").mkdir()  # another env's run, never picked for Pendulum
    (root / "sac").mkdir()
    return root


def _weights(victim) -> np.ndarray:
    from torch.nn.utils import parameters_to_vector

    return parameters_to_vector(victim.model.policy.parameters()).detach().numpy().copy()


def test_zoo_run_folder_picks_by_experiment_id_and_zero_is_the_latest(logs: Path) -> None:
    assert zoo_run_folder(logs, "ppo", ENV, 1) == logs / "ppo" / f"{ENV}_1"
    assert zoo_run_folder(logs, "PPO", ENV, 3) == logs / "ppo" / f"{ENV}_3"
    assert zoo_run_folder(logs, "ppo", ENV, 0) == logs / "ppo" / f"{ENV}_3"  # the highest N, not the count
    assert zoo_run_folder(logs / "ppo", "ppo", ENV, 1) == logs / "ppo" / f"{ENV}_1"  # logs/<algo>/ itself
    assert is_zoo_logs(logs, "ppo") and is_zoo_logs(logs / "ppo", "ppo")
    assert not is_zoo_logs(logs / "ppo" / f"{ENV}_1", "ppo") and not is_zoo_logs(logs, None)


@pytest.mark.parametrize("args, match", [
    (("ppo", ENV, 2), r"has no experiment 2 of Pendulum-v1 \(experiments there: 1, 3\)"),
    (("td3", ENV, 0), r"has no td3/ runs \(algorithms there: ppo, sac\)"),
    (("sac", ENV, 0), r"has no run of Pendulum-v1 .*envs there: none"),
    (("ppo", "Walker2d-v5", 0), r"has no run of Walker2d-v5 .*envs there: Hopper-v5, Pendulum-v1"),
    (("ppo", None, 0), r"pass --env to pick a run"),
    (("ppo", ENV, -1), r"--exp-id -1 must be a whole number >= 0"),
])
def test_a_run_that_is_not_there_is_one_line_naming_what_is(logs: Path, args, match) -> None:
    with pytest.raises(UserError, match=match) as info:
        zoo_run_folder(logs, *args)
    assert "\n" not in str(info.value)


def test_load_agent_loads_the_chosen_experiment_with_its_own_statistics(logs: Path) -> None:
    one = load_agent(logs, "ppo", env_id=ENV, exp_id=1)
    three = load_agent(logs, "ppo", env_id=ENV, exp_id=3)
    latest = load_agent(logs, "ppo", env_id=ENV)  # no exp_id: a logs root still means the latest run
    assert one.path == logs / "ppo" / f"{ENV}_1" / f"{ENV}.zip" and one.vecnormalize_path is None
    assert three.path == logs / "ppo" / f"{ENV}_3" / f"{ENV}.zip"
    assert three.vecnormalize_path == logs / "ppo" / f"{ENV}_3" / ENV / "vecnormalize.pkl"
    assert np.allclose(three.normalizer.mean, [0.3, -0.2, 0.3])  # run 3's statistics, not another run's
    assert latest.path == three.path and np.array_equal(_weights(latest), _weights(three))
    assert not np.array_equal(_weights(one), _weights(three))  # two different models really
    assert three.env_id == ENV and three.folder.kind == "rl-zoo"


def test_exp_id_outside_a_logs_folder_is_refused(logs: Path) -> None:
    with pytest.raises(UserError, match="picks a run in an rl-zoo logs folder"):
        load_agent("zoo:ppo-Hopper-v5", exp_id=1)
    with pytest.raises(UserError, match="picks a run in an rl-zoo logs folder"):
        load_agent(logs / "ppo" / f"{ENV}_1" / f"{ENV}.zip", exp_id=1)
    with pytest.raises(UserError, match="pass --algo and --env to pick a run"):
        load_agent(logs, exp_id=1)


def test_attack_cli_takes_a_logs_folder_with_algo_and_env(logs: Path, capsys) -> None:
    """``--agent logs --algo ppo --env ENV`` attacks the latest experiment (one short episode, no attack)."""
    code = main(["attack", "--agent", str(logs), "--algo", "ppo", "--env", ENV, "--attack", "none",
                 "--episodes", "1", "--no-progress"])
    out = capsys.readouterr().out
    assert code == 0
    assert f"{ENV}_3" in out and "vecnormalize.pkl" in out  # the statistics line names run 3's file
