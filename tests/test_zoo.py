"""The shipped zoo: every agent loads by name, matches its card (sha256, env), and behaves like its card says."""

import json

import numpy as np
import pytest

from robust_rl.agents import load_agent
from robust_rl.agents.zoo import ZOO_DIR, list_zoo, zoo_names
from robust_rl.agents.zoo_card import sha256
from robust_rl.cli import main
from robust_rl.eval import evaluate

NAMES = zoo_names()


def test_zoo_is_not_empty_and_lists(capsys):
    assert "ppo-LunarLanderContinuous-v3" in NAMES
    assert main(["zoo", "list", "--markdown"]) == 0
    out = capsys.readouterr().out
    assert all(f"zoo:{n}" in out for n in NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_card_matches_files_and_target(name):
    card = json.loads((ZOO_DIR / name / "card.json").read_text())
    for fname, digest in card["sha256"].items():
        assert sha256(ZOO_DIR / name / fname) == digest, f"{name}/{fname} changed since its card was written"
    assert card["episodes"] >= 100 and len(card["returns"]) == card["episodes"]
    assert np.mean(card["returns"]) == pytest.approx(card["mean_return"], abs=0.01)
    if card.get("target") is not None:
        assert card["meets_target"] == (card["mean_return"] >= card["target"])
    assert card["command"] and card["recipe_file"]


@pytest.mark.parametrize("name", NAMES)
def test_agent_loads_by_name_and_replays_its_card(name):
    card = json.loads((ZOO_DIR / name / "card.json").read_text())
    victim = load_agent(f"zoo:{name}")
    assert victim.algo == card["algo"]
    result = evaluate(victim, card["env_id"], None, episodes=3, seed=card["eval_seed"])
    # Same seeds as the card's first three episodes; bit-equality is not portable across CPUs (BLAS kernels),
    # so compare within the spread the card measured.
    expected = np.array(card["returns"][:3])
    assert np.abs(result.returns - expected).max() <= max(3 * card["std_return"], 1e-6) + 1.0


def test_list_zoo_cards_have_the_table_fields():
    for card in list_zoo():
        assert {"name", "algo", "env_id", "timesteps", "mean_return", "std_return"} <= set(card)
