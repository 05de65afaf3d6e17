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


REPLAY_EPISODES = 16  # the card's first batch: evaluate() ran its 100 episodes 16 at a time
# Default run: the LunarLander agents (short episodes) and one MuJoCo agent; the rest are `expensive`.
CHEAP = {"ppo-LunarLanderContinuous-v3", "ppo-las-LunarLanderContinuous-v3", "ddqn-LunarLanderContinuous-v3",
         "ddqn-las-LunarLanderContinuous-v3", "ppo-Hopper-v5"}


def _replay(victim, card, *, torch_forward: bool, n_envs: int = 16):
    if torch_forward:
        victim._fast = None  # SB3's torch forward pass instead of the numpy twin
    result = evaluate(victim, card["env_id"], None, episodes=REPLAY_EPISODES, seed=card["eval_seed"],
                      n_envs=n_envs)
    return result.returns, np.array([r["length"] for r in result.records])


@pytest.mark.parametrize("name", [pytest.param(n, marks=() if n in CHEAP else pytest.mark.expensive)
                                  for n in NAMES])
def test_agent_loads_by_name_and_replays_its_card(name):
    """The card's first 16 episodes, replayed with the card's batch layout (16 envs stepped together).

    float32 matrix products round differently for other batch sizes (HalfCheetah's first episode moves by 70
    with one env instead of 16), so a replay is exact only while its batch is the card's. All 16 episodes
    run in the card's batch until the first one ends; after that the card's run refills the slot and this
    one does not. So: episodes that end first (all of them where episodes have a fixed length) reproduce the
    card to its last stored digit (3 decimals), with the forward pass the card was evaluated with (torch, or
    the numpy twin for cards written after it). The rest agree within the spread that a change of batch
    layout alone causes, measured here by replaying the same episodes 8 at a time."""
    card = json.loads((ZOO_DIR / name / "card.json").read_text())
    victim = load_agent(f"zoo:{name}")
    assert victim.algo == card["algo"]
    expected = np.array(card["returns"][:REPLAY_EPISODES])
    has_numpy = getattr(victim, "_fast", None) is not None

    def exact(returns):
        return np.round(returns, 3) == expected

    got, lengths = _replay(victim, card, torch_forward=not has_numpy)
    if has_numpy and not exact(got).all():
        got, lengths = _replay(victim, card, torch_forward=True)
    same_batch = lengths == lengths.min()
    assert exact(got)[same_batch].all(), (name, (got - expected)[same_batch])
    if not same_batch.all():
        other_layout, _ = _replay(victim, card, torch_forward=victim._fast is None, n_envs=8)
        tol = np.abs(other_layout - got).max() + 1e-3
        assert np.abs(got - expected).max() <= tol, (name, got - expected, tol)


def test_list_zoo_cards_have_the_table_fields():
    for card in list_zoo():
        assert {"name", "algo", "env_id", "timesteps", "mean_return", "std_return"} <= set(card)


def test_zoo_check_tells_a_reproduction_from_a_different_run(tmp_path):
    """A rerun of the same recipe and seed is bit-identical to the published agent; another seed is not."""
    from test_train import _recipe  # pytest puts tests/ on sys.path

    from robust_rl.agents.zoo_card import add_to_zoo, check_run
    from robust_rl.train.runner import train

    recipe = _recipe(tmp_path)
    zoo_dir = tmp_path / "zoo"
    first = train(recipe, "Pendulum-v1", seed=0, out=tmp_path / "a", progress=False)
    add_to_zoo(first, "tiny", episodes=3, zoo_dir=zoo_dir)
    again = train(recipe, "Pendulum-v1", seed=0, out=tmp_path / "b", progress=False)
    same = check_run(again, "tiny", zoo_dir=zoo_dir)
    assert same["verdict"] == "bit-identical" and same["weights_identical"] and same["max_abs_weight_diff"] == 0.0
    assert same["vecnormalize_identical"] is True  # the tiny recipe normalises observations
    assert same["returns_identical"] and same["mean_difference"] == pytest.approx(0.0, abs=1e-3)
    other = check_run(train(recipe, "Pendulum-v1", seed=1, out=tmp_path / "c", progress=False), "tiny",
                      zoo_dir=zoo_dir)
    assert not other["weights_identical"] and other["max_abs_weight_diff"] > 0
    assert other["verdict"] in ("within noise", "different")
    with pytest.raises(ValueError, match="holds 3 episode returns"):
        check_run(again, "tiny", episodes=5, zoo_dir=zoo_dir)


def test_loading_a_zoo_agent_checks_its_files_against_the_card(tmp_path, monkeypatch):
    import shutil

    import robust_rl.agents.zoo as zoo

    shutil.copytree(ZOO_DIR / "ppo-LunarLanderContinuous-v3", tmp_path / "good")
    monkeypatch.setattr(zoo, "ZOO_DIR", tmp_path)
    assert load_agent("zoo:good").algo == "ppo"  # intact: loads
    shutil.copytree(tmp_path / "good", tmp_path / "flipped")
    model = tmp_path / "flipped" / "model.zip"
    raw = bytearray(model.read_bytes())
    raw[len(raw) // 2] ^= 0x01  # one bit
    model.write_bytes(bytes(raw))
    with pytest.raises(ValueError, match=r"^zoo:flipped/model.zip does not match its card \(sha256") as err:
        load_agent("zoo:flipped")
    assert "\n" not in str(err.value)
    shutil.copytree(tmp_path / "good", tmp_path / "extra")
    (tmp_path / "extra" / "vecnormalize.pkl").write_bytes(b"not listed")
    with pytest.raises(ValueError, match="holds vecnormalize.pkl, which its card does not list"):
        load_agent("zoo:extra")
    with pytest.raises(ValueError, match="no zoo agent named 'nothere'"):
        load_agent("zoo:nothere")
