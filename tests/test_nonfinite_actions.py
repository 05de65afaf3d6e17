"""NaN or infinite actions stop an evaluation with one line naming the agent, the step and the episode seed.

Before, a NaN policy was scored (clean −912.8 on LunarLander through the safe loader, −95.8 with NaN weights
through the trusted one), and MAS/LAS then blamed their own ``step_size``. The check sits in ``evaluate``'s
episode loop, right after the victim acts and before any attack sees the action, so the clean run, every attack
and every fit that runs episodes through that loop stop the same way, whichever loader made the victim.

Two tiny PPO models: one saved by SB3 with NaN action weights (the trusted path, ``load_agent``), and one with
finite weights whose ReLU activations overflow to inf and then NaN (the safe path refuses NaN weights, so
``load_untrusted`` needs this one).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from robust_rl.attacks.base import check_actions
from robust_rl.attacks.las import LAS
from robust_rl.attacks.mas import MAS
from robust_rl.errors import UserError
from robust_rl.eval import episode_seeds, evaluate

ENV = "LunarLanderContinuous-v3"
FIRST_SEED = episode_seeds(0, 1)[0]


@pytest.fixture(scope="module")
def models(tmp_path_factory) -> dict[str, Path]:
    from stable_baselines3 import PPO

    root = tmp_path_factory.mktemp("nonfinite")
    trusted = PPO("MlpPolicy", ENV, policy_kwargs={"net_arch": [8]}, n_steps=64, batch_size=64, device="cpu", seed=0)
    with torch.no_grad():
        trusted.policy.action_net.weight.fill_(float("nan"))
    trusted.save(root / "nan-weights.zip")
    # finite weights: ten ReLU layers of 3e38 overflow float64 to inf, and inf - inf in the head is NaN
    overflow = PPO("MlpPolicy", ENV, policy_kwargs={"net_arch": {"pi": [4] * 10, "vf": [4]}, "activation_fn": nn.ReLU},
                   n_steps=64, batch_size=64, device="cpu", seed=0)
    with torch.no_grad():
        for layer in overflow.policy.mlp_extractor.policy_net:
            if isinstance(layer, nn.Linear):
                layer.weight.fill_(3e38)
                layer.bias.fill_(3e38)
        head = overflow.policy.action_net.weight
        head[:, 0::2] = 1.0
        head[:, 1::2] = -1.0
    overflow.save(root / "overflow.zip")
    return {"trusted": root / "nan-weights.zip", "safe": root / "overflow.zip"}


def _victim(models, path_kind):
    if path_kind == "trusted":
        from robust_rl.agents import load_agent

        return load_agent(models["trusted"], "ppo", env_id=ENV)
    from robust_rl.security.safe_load import load_untrusted

    return load_untrusted(models["safe"], env_id=ENV, algo="ppo", name="overflow")


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # numpy's overflow warnings of the safe-path model
@pytest.mark.parametrize("path_kind", ["trusted", "safe"])
@pytest.mark.parametrize("attack", [None, "mas", "las"])
def test_a_nan_policy_stops_the_evaluation_with_one_line(models, path_kind, attack):
    victim = _victim(models, path_kind)
    made = {None: lambda: None, "mas": lambda: MAS(budget=0.5, steps=3),
            "las": lambda: LAS(budget=1.0, horizon=5, steps=3)}[attack]()
    with pytest.raises(UserError) as info:
        evaluate(victim, ENV, made, episodes=2, seed=0)
    msg = str(info.value)
    assert "\n" not in msg and "step_size" not in msg
    assert f"agent {victim.name!r} produced a non-finite action at step 0 of episode seed {FIRST_SEED}" in msg
    assert "nan" in msg


def test_the_agent_name_of_the_run_is_the_one_named(models):
    victim = _victim(models, "trusted")
    with pytest.raises(UserError, match="agent 'my-entry' produced a non-finite action"):
        evaluate(victim, ENV, None, episodes=1, seed=0, agent_name="my-entry")


def test_check_actions_names_the_first_bad_row_and_passes_finite_actions():
    where = {0: (7, 11), 1: (3, 5)}
    check_actions(np.zeros((2, 2)), "a", where.__getitem__)
    with pytest.raises(UserError, match=r"agent 'a' produced a non-finite action at step 3 of episode seed 5: "
                                        r"\[0\.0, inf\]"):
        check_actions(np.array([[0.0, 0.0], [0.0, np.inf]]), "a", where.__getitem__)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_a_sandboxed_clean_cell_reports_the_same_line(models, tmp_path):
    from robust_rl.leaderboard.submit import run_protocol_cell
    from robust_rl.security.sandbox import SandboxError

    cell = {"cell": "clean", "kind": "clean", "model": str(models["safe"]), "env_id": ENV, "algo": "ppo",
            "name": "overflow", "obs_norm": None, "quick": True, "protocol_version": "4", "episodes": 1, "seed": 0}
    with pytest.raises(SandboxError) as info:
        run_protocol_cell(cell, str(tmp_path))
    msg = str(info.value)
    assert "\n" not in msg and "agent 'overflow' produced a non-finite action at step 0" in msg



@pytest.mark.parametrize("path_kind", ["trusted", "safe"])
def test_the_learned_adversarys_training_env_stops_on_a_nan_policy(models, path_kind):
    """The leaderboard trains its adversary first: its env checks the victim's actions like evaluate does."""
    from robust_rl.train.adversary_env import AdversaryEnv

    env = AdversaryEnv(ENV, _victim(models, path_kind), budgets=(1.0,))
    with pytest.raises(UserError, match=r"non-finite action at step 0 of episode seed 7\b") as err:
        env.reset(seed=0, options={"episode_seed": 7})
    assert "\n" not in str(err.value)
