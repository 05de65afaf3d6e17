"""Threat models in attacks/: every shipped file loads, names resolve, validation names the bad key/value."""

import math
from pathlib import Path

import pytest
import yaml

from robust_rl.attacks.threat import ThreatModel, default_folder, load_threat, parse_threat

ROOT = Path(__file__).resolve().parents[1]


def test_every_shipped_threat_file_loads():
    files = sorted((ROOT / "attacks").glob("*.yaml"))
    assert any(f.stem == "action-l2l2-h5" for f in files)
    assert sum(f.stem.startswith("paper-") for f in files) == 8
    for f in files:
        t = load_threat(f)
        assert t.name == f.stem
        assert t.budgets and t.suite
        for grid in t.budgets.values():
            assert list(grid) == sorted(set(grid))


def test_main_track_and_name_resolution():
    t = load_threat("action-l2l2-h5")
    assert (t.spatial, t.temporal, t.horizon, t.relative) == ("l2", "l2", 5, False)
    assert default_folder() == ROOT / "attacks"
    for env in ("Hopper-v5", "Walker2d-v5", "HalfCheetah-v5", "BipedalWalker-v3", "LunarLanderContinuous-v3"):
        assert 4 <= len(t.budgets_for(env)) <= 6
    # the per-step cap that fits every window: b = B / sqrt(H) for l2 temporal, B / H for l1 or 'B/H'
    assert t.step_cap(1.0) == pytest.approx(1 / math.sqrt(5))
    assert load_threat("paper-l2l1-h10").step_cap(4.0) == pytest.approx(0.4)
    assert parse_threat({"temporal": "l1", "horizon": 4}).step_cap(2.0) == pytest.approx(0.5)
    paper = load_threat("paper-l1l2-h5")
    assert paper.budgets_for("LunarLanderContinuous-v3") == (3.0, 4.0, 5.0) and paper.step_budget == "B/H"


def test_budgets_for_an_env_without_a_grid_names_env_and_file():
    t = load_threat("action-l2l2-h5")
    with pytest.raises(ValueError, match=r"attacks/action-l2l2-h5.yaml.*no budget grid for 'Pendulum-v1'"):
        t.budgets_for("Pendulum-v1")


@pytest.mark.parametrize("raw, match", [  # the schema's lines (robust_rl.attacks.threat_schema), then the parser's
    ({"horizn": 5}, r"unknown key 'horizn' \(did you mean 'horizon'\?\); allowed: budgets, "),
    ({"spatial": "l3"}, r"key 'spatial': 'l3'; use one of l1, l2, linf$"),
    ({"temporal": "linf"}, r"key 'temporal': 'linf'; use one of l1, l2$"),
    ({"horizon": 0}, r"key 'horizon': 0 is less than the minimum of 1"),
    ({"horizon": 2.5}, r"key 'horizon': expected a whole number >= 1, got 2.5"),
    ({"relative": "yes"}, r"key 'relative': expected true or false, got 'yes'"),
    ({"step_budget": "B"}, r"key 'step_budget': 'B'; use one of window, B/H"),
    ({"budgets": {"Hoper-v5": [1]}}, r"unknown env id 'Hoper-v5'"),
    ({"budgets": {"Hopper-v5": [1, -1]}}, r"key 'budgets.Hopper-v5\[1\]': -1 is less than the minimum of 0"),
    ({"budgets": {"Hopper-v5": [1, "x"]}}, r"must be a number, got 'x'"),
    ({"budgets": {"Hopper-v5": [2, 1]}}, r"must increase strictly"),
    ({"budgets": {"Hopper-v5": []}}, r"key 'budgets.Hopper-v5' is empty"),
    ({"suite": {"fgsm": {}}}, r"unknown key 'suite.fgsm'; the suite's attacks are random, mas, "),
    ({"suite": {"mas": {"stepz": 3}}}, r"unknown key 'suite.mas.stepz' \(did you mean 'steps'\?\)"),
    ({"suite": {"las": {"budget": 3}}}, r"unknown key 'suite.las.budget'; allowed: "),
    ({"suite": {"universal": {"populaton": 3}}}, r"unknown key 'suite.universal.populaton' \(did you mean "),
    ({"suite": {"mas": 3}}, r"key 'suite.mas': expected a mapping of options"),
])
def test_validation_names_the_bad_key_or_value(raw, match):
    with pytest.raises(ValueError, match=match) as info:
        parse_threat(raw, source="x.yaml")
    assert "\n" not in str(info.value) and "in x.yaml" in str(info.value)


def test_file_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="action-l2l2-h5"):
        load_threat("no-such-threat")
    bad = tmp_path / "bad.yaml"
    bad.write_text("spatial: [l2\n")
    with pytest.raises(ValueError, match="not valid YAML"):
        load_threat(bad)
    good = tmp_path / "mine.yaml"
    good.write_text(yaml.safe_dump({"spatial": "l1", "temporal": "l1", "horizon": 3,
                                    "budgets": {"Pendulum-v1": [0.5, 1]}, "suite": ["random", "las"]}))
    t = load_threat(good)
    assert isinstance(t, ThreatModel) and t.name == "mine" and t.suite == {"random": {}, "las": {}}
    assert t.budgets_for("Pendulum-v1") == (0.5, 1.0)
    assert parse_threat(t.to_dict()).to_dict() == t.to_dict()  # round trip


def test_sweep_grids_take_a_threat_file():
    from robust_rl.eval.grid import GridError, expand, parse_grid

    grid = parse_grid({"agents": [{"agent": "a.zip", "env": "Hopper-v5"}, {"agent": "b.zip", "env": "Pendulum-v1"},
                                  {"agent": "c.zip", "env": "LunarLanderContinuous-v3"}][::2],
                       "attacks": ["none", "random", "las"], "threat": "action-l2l2-h5"})
    t = load_threat("action-l2l2-h5")
    assert grid.threat == "action-l2l2-h5" and grid.step_budget == "B/sqrt(H)" and grid.horizons == [5]
    cells = expand(grid)
    for env in ("Hopper-v5", "LunarLanderContinuous-v3"):
        las = sorted(c["budget"] for c in cells if c["env_id"] == env and c["attack"] == "las")
        assert las == list(t.budgets_for(env))
        rnd = {c["budget"]: c["step_budget"] for c in cells if c["env_id"] == env and c["attack"] == "random"}
        assert all(b == pytest.approx(t.step_cap(B)) for B, b in rnd.items())
    with pytest.raises(GridError, match=r"\['horizons'\] are set by 'threat: action-l2l2-h5'"):
        parse_grid({"agents": [{"agent": "a.zip", "env": "Hopper-v5"}], "threat": "action-l2l2-h5", "horizons": [3]})
    with pytest.raises(GridError, match="no budget grid for 'Pendulum-v1'"):
        parse_grid({"agents": [{"agent": "b.zip", "env": "Pendulum-v1"}], "threat": "action-l2l2-h5"})
    own = parse_grid({"agents": [{"agent": "b.zip", "env": "Pendulum-v1"}], "threat": "paper-l1l1-h10",
                      "budgets": [1.0]})
    assert own.budgets_for("Pendulum-v1") == [1.0] and own.step_budget == "B/H" and own.spatial == ["l1"]


def test_recipe_adversary_blocks_take_a_threat_file(tmp_path):
    from robust_rl.train.adversarial import build_attack
    from robust_rl.train.recipes import RecipeError, resolve_recipe

    recipe = tmp_path / "ppo.yaml"
    recipe.write_text(yaml.safe_dump({"Hopper-v5": {"adversary": {
        "attack": "mas", "threat": "action-l2l2-h5", "budget": 0.5,
        "eval_attacks": [{"name": "las", "attack": "las", "budget": 0.5, "threat": "paper-l1l2-h10"}]}}}))
    adv = resolve_recipe(recipe, "Hopper-v5")["adversary"]
    mas = build_attack(adv)
    assert mas.budget == pytest.approx(0.5 / math.sqrt(5)) and mas.spatial_p == 2.0  # b = B / sqrt(H)
    las = build_attack(adv["eval_attacks"][0])
    assert (las.budget, las.horizon, las.spatial_p, las.temporal_p) == (0.5, 10, 1.0, 2.0)
    recipe.write_text(yaml.safe_dump({"Hopper-v5": {"adversary": {"attack": "las", "threat": "action-l2l2-h5",
                                                                  "horizon": 3, "budget": 1}}}))
    with pytest.raises(RecipeError, match=r"\['horizon'\] are set by 'threat: action-l2l2-h5'"):
        resolve_recipe(recipe, "Hopper-v5")


def test_cli_adversary_overrides_are_expanded_with_the_threat(tmp_path):
    """``robust-rl train ... --adversary mas --adv-budget B [--threat T]``: the override goes through the threat
    model like the recipe's own block (MAS gets the per-step cap b = B / sqrt(H), not B itself)."""
    from robust_rl.train.adversarial import build_attack
    from robust_rl.train.recipes import resolve_recipe

    recipe = tmp_path / "ppo.yaml"
    recipe.write_text(yaml.safe_dump({"Hopper-v5": {"adversary": {"attack": "las", "threat": "action-l2l2-h5",
                                                                  "budget": 0.5}}}))
    adv = resolve_recipe(recipe, "Hopper-v5", adversary={"attack": "mas", "budget": 0.25})["adversary"]
    assert build_attack(adv).budget == pytest.approx(0.25 / math.sqrt(5))
    adv = resolve_recipe(recipe, "Hopper-v5", adversary={"threat": "paper-l1l2-h10", "budget": 1.0})["adversary"]
    las = build_attack(adv)
    assert (las.budget, las.horizon, las.spatial_p, las.temporal_p) == (1.0, 10, 1.0, 2.0)
    plain = tmp_path / "plain.yaml"
    plain.write_text(yaml.safe_dump({"Hopper-v5": {"adversary": {"attack": "las", "horizon": 3, "budget": 1}}}))
    adv = resolve_recipe(plain, "Hopper-v5", adversary={"threat": "action-l2l2-h5"})["adversary"]
    assert build_attack(adv).horizon == 5  # the override's threat replaces the hand-set horizon
