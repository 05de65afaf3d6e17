"""The shipped zoo: every agent loads by name, matches its card (sha256, env), and behaves like its card says."""

import json

import numpy as np
import pytest

from robust_rl.agents import load_agent
from robust_rl.agents.zoo import ZOO_DIR, list_zoo, zoo_names
from robust_rl.agents.zoo_card import chaos_probe, jittered_victim, replay_agreement
from robust_rl.cli import main
from robust_rl.eval import evaluate
from robust_rl.io import sha256_file
from robust_rl.leaderboard.normalise import constants
from robust_rl.platform_info import describe_differences, platform_differences

NAMES = zoo_names()
REPLAY_EPISODES = 16  # the card's first batch: evaluate() ran its 100 episodes 16 at a time
# Default run: the LunarLander agents (short episodes) and one MuJoCo agent; the rest are `expensive`.
CHEAP = {"ppo-LunarLanderContinuous-v3", "ppo-las-LunarLanderContinuous-v3", "ddqn-LunarLanderContinuous-v3",
         "ddqn-las-LunarLanderContinuous-v3", "ppo-Hopper-v5"}


def test_zoo_is_not_empty_and_lists(capsys):
    assert "ppo-LunarLanderContinuous-v3" in NAMES
    assert main(["zoo", "list", "--markdown"]) == 0
    out = capsys.readouterr().out
    assert all(f"zoo:{n}" in out for n in NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_card_matches_files_and_target(name):
    card = json.loads((ZOO_DIR / name / "card.json").read_text())
    for fname, digest in card["sha256"].items():
        assert sha256_file(ZOO_DIR / name / fname) == digest, f"{name}/{fname} changed since its card was written"
    assert card["episodes"] >= 100 and len(card["returns"]) == card["episodes"]
    assert np.mean(card["returns"]) == pytest.approx(card["mean_return"], abs=0.01)
    if card.get("target") is not None:
        assert card["meets_target"] == (card["mean_return"] >= card["target"])
    assert card["command"] and card["recipe_file"]


def _replay(victim, card, *, torch_forward: bool = False, n_envs: int = 16, seed_offset: int = 0):
    if torch_forward:
        victim._fast = None  # SB3's torch forward pass instead of the numpy twin
    result = evaluate(victim, card["env_id"], None, episodes=REPLAY_EPISODES, seed=card["eval_seed"] + seed_offset,
                      n_envs=n_envs)
    return result.returns, np.array([r["length"] for r in result.records])


def _unit(env_id: str) -> float:
    c = constants(env_id)
    return c["r_ref"] - c["r_low"]


@pytest.mark.parametrize("name", [pytest.param(n, marks=() if n in CHEAP else pytest.mark.expensive)
                                  for n in NAMES])
def test_agent_loads_by_name_and_agrees_with_its_card(name):
    """The card's first 16 episodes, replayed with the card's batch layout (16 envs stepped together).

    On the platform that wrote the card (same processor, BLAS kernel and library versions: the card's
    ``platform``), the episodes that end first (all of them where episodes have a fixed length) reproduce the
    card to its last stored digit. Anywhere else float rounding differs, so the check is statistical
    (``replay_agreement``): most of the seeds that a rounding-sized perturbation does not move here agree
    closely, and the mean difference is within noise. Cards written before the numpy forward pass existed
    were evaluated with SB3's torch forward, which the replay falls back to."""
    card = json.loads((ZOO_DIR / name / "card.json").read_text())
    victim = load_agent(f"zoo:{name}")
    assert victim.algo == card["algo"]
    expected = np.array(card["returns"][:REPLAY_EPISODES])
    got, lengths = _replay(victim, card)
    if not platform_differences(card.get("platform")):
        same_batch = lengths == lengths.min()
        assert (np.round(got, 3) == expected)[same_batch].all(), (name, (got - expected)[same_batch])
        return
    unit = _unit(card["env_id"])

    def check(got):
        probe = chaos_probe(got, _replay(jittered_victim(victim), card)[0], unit)
        return replay_agreement(got, expected, unit, chaotic=probe["chaotic"], seed_tol=probe["tolerance"])

    verdict = check(got)
    if not verdict["ok"] and getattr(victim, "_fast", None) is not None:
        verdict = check(_replay(victim, card, torch_forward=True)[0])
    assert verdict["ok"], (name, verdict, describe_differences(card.get("platform")))


_DETERMINISM_SCRIPT = """
import json, sys
from robust_rl.agents import load_agent
from robust_rl.agents.zoo import ZOO_DIR
from robust_rl.eval import evaluate
episodes, out = int(sys.argv[1]), {}
for name in sys.argv[2:]:
    card = json.loads((ZOO_DIR / name / "card.json").read_text())
    res = evaluate(load_agent(f"zoo:{name}"), card["env_id"], None, episodes=episodes, seed=card["eval_seed"],
                   n_envs=16)
    out[name] = [float(r).hex() for r in res.returns]
print(json.dumps(out))
"""


def test_zoo_replays_are_identical_in_two_fresh_processes():
    """Determinism, exact and on any machine: two fresh interpreters replay the cheap agents to the same bits."""
    import subprocess
    import sys

    names = sorted(CHEAP)
    cmd = [sys.executable, "-c", _DETERMINISM_SCRIPT, str(REPLAY_EPISODES), *names]
    runs = [subprocess.run(cmd, capture_output=True, text=True,
                           check=True) for _ in range(2)]
    first, second = (json.loads(r.stdout.strip().splitlines()[-1]) for r in runs)
    assert set(first) == set(names)
    assert first == second


def test_the_card_check_catches_dropped_normalisation_and_wrong_seeds():
    """The statistical check still fails the bugs it exists for: observation statistics left out (Hopper
    scores ~320 instead of ~3510) and the right agent replayed on other episode seeds (LunarLander)."""
    card = json.loads((ZOO_DIR / "ppo-Hopper-v5" / "card.json").read_text())
    victim = load_agent("zoo:ppo-Hopper-v5")
    assert victim.normalizer is not None
    victim.normalizer = None
    got, _ = _replay(victim, card)
    verdict = replay_agreement(got, card["returns"][:REPLAY_EPISODES], _unit(card["env_id"]))
    assert not verdict["ok"] and verdict["within"] == 0.0 and verdict["mean_shift"] < -0.5
    for name in ("ppo-LunarLanderContinuous-v3", "ddqn-LunarLanderContinuous-v3"):
        card = json.loads((ZOO_DIR / name / "card.json").read_text())
        got, _ = _replay(load_agent(f"zoo:{name}"), card, seed_offset=1000)
        verdict = replay_agreement(got, card["returns"][:REPLAY_EPISODES], _unit(card["env_id"]))
        assert not verdict["ok"], (name, verdict)


def test_replay_agreement_known_answers():
    unit = 100.0  # tolerance 0.5 return units per seed at the default 0.005
    ref = np.arange(8, dtype=float)
    assert replay_agreement(ref + 0.4, ref, unit)["ok"]
    two_diverged = ref.copy()
    two_diverged[:2] += 50.0  # 6 of 8 seeds agree: 0.75, the default minimum
    v = replay_agreement(two_diverged, ref, unit)
    assert v["ok"] and v["within"] == 0.75 and v["max_abs_diff"] == 50.0
    three_diverged = ref.copy()
    three_diverged[:3] += 0.6
    assert not replay_agreement(three_diverged, ref, unit)["ok"]
    # chaotic seeds are left out of the per-seed check, not out of the mean check
    chaotic = np.zeros(8, bool)
    chaotic[:3] = True
    assert replay_agreement(three_diverged, ref, unit, chaotic=chaotic)["ok"]
    shifted = ref - 3.0  # every seed 3 units low: a systematic shift, caught in the mean even if all are chaotic
    v = replay_agreement(shifted, ref, unit, chaotic=np.ones(8, bool))
    assert v["within"] is None and not v["mean_ok"] and not v["ok"]
    noisy = ref + np.array([3.0, -3.0, 2.0, -2.0, 1.0, -1.0, 0.5, -0.5])  # symmetric chaos: the mean holds
    assert replay_agreement(noisy, ref, unit, chaotic=np.ones(8, bool))["ok"]
    with pytest.raises(ValueError, match="cannot be compared"):
        replay_agreement(ref[:3], ref, unit)


def test_list_zoo_cards_have_the_table_fields():
    for card in list_zoo():
        assert {"name", "algo", "env_id", "timesteps", "mean_return", "std_return"} <= set(card)


def test_zoo_check_tells_a_reproduction_from_a_different_run(tmp_path):
    """A rerun of the same recipe and seed is bit-identical to the published agent; another seed is not."""
    from test_train import _recipe  # pytest puts tests/ on sys.path

    from robust_rl.train.cards import add_to_zoo, check_run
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
