"""What the README tells a newcomer stays true: its zoo table is the zoo, and its two Python examples run (made
cheap: one episode, one tiny PPO rollout), with the API they show."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from robust_rl.agents.zoo import zoo_card, zoo_names

README = Path(__file__).resolve().parents[1] / "README.md"


def _python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(), re.S)


def test_the_zoo_table_lists_every_shipped_agent_and_the_right_count() -> None:
    text = README.read_text()
    count = re.search(r"`robust-rl zoo list`: (\d+)\)", text)
    assert count is not None and int(count.group(1)) == len(zoo_names())
    listed = {}
    for env, prefixes in re.findall(r"^\| ([A-Za-z0-9]+-v\d+) \| (`[^|]+`) \|$", text, re.M):
        listed |= {f"{p}-{env}": env for p in re.findall(r"`([^`]+)`", prefixes)}
    assert set(listed) == set(zoo_names())
    assert {n: zoo_card(n)["env_id"] for n in listed} == listed  # each in its own env's row


def _cheap(code: str, replacements: list[tuple[str, str]]) -> str:
    for old, new in replacements:
        assert old in code, f"the README example changed ({old!r} is gone): update this test with it"
        code = code.replace(old, new)
    return code


def test_the_evaluate_example_runs_and_the_attack_hurts(capsys) -> None:
    (code,) = [b for b in _python_blocks() if "evaluate(" in b]
    scope: dict = {}
    exec(_cheap(code, [("episodes=3", "episodes=1")]), scope)  # noqa: S102 (the README's own code)
    result = scope["result"]
    assert len(result.records) == 1 and math.isfinite(result.mean_return)
    assert result.mean_return < 100.0  # LAS at B = 3 crashes the lander (255.9 unattacked on its card)
    assert "spent_l2" in capsys.readouterr().out


@pytest.mark.filterwarnings("ignore")
def test_the_training_example_runs_with_the_adversary_in_the_loop() -> None:
    (code,) = [b for b in _python_blocks() if "AdversarialActionVecEnv" in b]
    code = _cheap(code, [('PPO("MlpPolicy", env)', 'model = PPO("MlpPolicy", env, n_steps=16, batch_size=16, '
                                                    'policy_kwargs={"net_arch": [8]}, device="cpu")\nmodel'),
                         ("learn(20_000", "learn(64")])
    scope: dict = {}
    exec(code, scope)  # noqa: S102 (the README's own code)
    env, model = scope["env"], scope["model"]
    assert model.num_timesteps >= 64
    assert type(env).__name__ == "AdversarialActionVecEnv" and env.num_envs == 4
