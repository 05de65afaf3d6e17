"""Grid and recipe files checked by their JSON Schemas: one-line errors naming the file and the key."""

from __future__ import annotations

from pathlib import Path

import pytest

from robust_rl.eval.grid import GRID_SCHEMA, GridError, load_grid
from robust_rl.spec_schema import key_path, problem
from robust_rl.train.recipe_schema import RECIPE_FILE_SCHEMA
from robust_rl.train.recipes import RecipeError, load_recipe_file, split_recipe

ROOT = Path(__file__).resolve().parents[1]
AGENT = "agents: [{agent: x.zip, env: Pendulum-v1}]\n"


def test_key_path_spells_lists_and_mappings() -> None:
    assert key_path(["agents", 0, "env"]) == "agents[0].env"
    assert key_path([]) == ""


@pytest.mark.parametrize("path", sorted((ROOT / "eval").glob("*.yaml")), ids=lambda p: p.name)
def test_shipped_grids_conform(path: Path) -> None:
    import yaml

    assert problem(yaml.safe_load(path.read_text()), GRID_SCHEMA, label="grid key") is None


@pytest.mark.parametrize("path", sorted((ROOT / "train").glob("*.yaml")), ids=lambda p: p.name)
def test_shipped_recipes_conform(path: Path) -> None:
    import yaml

    assert problem(yaml.safe_load(path.read_text()), RECIPE_FILE_SCHEMA) is None


@pytest.mark.parametrize("text,message", [
    ("budgts: [1]\n", "grid eval/x.yaml: unknown grid key 'budgts' (did you mean 'budgets'?); allowed: agents, "),
    ("deterministic: 'yes'\n", "grid eval/x.yaml: grid key 'deterministic': expected true or false, got 'yes'"),
    ("step_budget: B*H\n", "grid eval/x.yaml: grid key 'step_budget': 'B*H'; use one of B/H, B/sqrt(H), B"),
    ("budgets: {a: 1}\n", "grid key 'budgets': expected a number or a list of them, got {'a': 1}"),
    ("attack_options: {stepz: 3}\n", "unknown grid key 'attack_options.stepz' (did you mean 'steps'?)"),
    ("agents: [{agent: y.zip, env: Pendulum-v1}, {agent: x.zip, envv: Pendulum-v1}]\n",
     "unknown grid key 'agents[1].envv' (did you mean 'env'?)"),
    ("agents: []\n", "grid key 'agents' is empty; give at least one value"),
])
def test_bad_grid_files_name_the_file_and_the_key(tmp_path, monkeypatch, text, message) -> None:
    (tmp_path / "eval").mkdir()
    (tmp_path / "eval" / "x.yaml").write_text(text if text.startswith("agents:") else AGENT + text)
    monkeypatch.chdir(tmp_path)
    with pytest.raises(GridError) as err:
        load_grid("eval/x.yaml")
    assert message in str(err.value) and "\n" not in str(err.value)


def test_a_grid_file_that_is_no_mapping_says_what_it_should_be(tmp_path, monkeypatch) -> None:
    (tmp_path / "g.yaml").write_text("- 1\n- 2\n")
    monkeypatch.chdir(tmp_path)
    with pytest.raises(GridError, match=r"^grid g\.yaml: expected a mapping of grid keys, got \[1, 2\]$"):
        load_grid("g.yaml")


@pytest.mark.parametrize("text,message", [
    ("Hopper-v5:\n  n_envs: abc\n", "recipe train/r.yaml: key 'Hopper-v5.n_envs': expected a whole number"),
    ("Hopper-v5:\n  n_timesteps: 1e6\n", "got '1e6'"),
    ("Hopper-v5:\n  normalize: {norm_obs: true, clip: 3}\n",
     "unknown key 'Hopper-v5.normalize.clip' (did you mean 'clip_obs'?)"),
    ("Hopper-v5:\n  vec_env: fork\n", "key 'Hopper-v5.vec_env': 'fork'; use one of dummy, subproc"),
    ("Hopper-v5:\n  learning_rate: {schedule: cosine, initial: 1.0}\n", "'Hopper-v5.learning_rate.schedule'"),
    ("- 1\n", "recipe train/r.yaml: expected a mapping of env id -> hyperparameters, got [1]"),
])
def test_bad_recipe_files_name_the_file_and_the_key(tmp_path, monkeypatch, text, message) -> None:
    (tmp_path / "train").mkdir()
    (tmp_path / "train" / "r.yaml").write_text(text)
    monkeypatch.chdir(tmp_path)
    with pytest.raises(RecipeError) as err:
        load_recipe_file("train/r.yaml")
    assert message in str(err.value) and "\n" not in str(err.value)


def test_recipe_keys_are_checked_against_the_algorithm() -> None:
    from stable_baselines3 import PPO, SAC

    with pytest.raises(RecipeError, match=r"unknown recipe key 'n_stepz' \(did you mean 'n_steps'\?\); it is neither "
                                          r"a runner option \(.*\) nor an argument of PPO"):
        split_recipe({"policy": "MlpPolicy", "n_stepz": 3}, PPO)
    with pytest.raises(RecipeError, match="unknown recipe key 'clip_range'.*nor an argument of SAC"):
        split_recipe({"policy": "MlpPolicy", "clip_range": 0.2}, SAC)
    runner, kwargs = split_recipe({"policy": "MlpPolicy", "clip_range": 0.2, "n_envs": 2}, PPO)
    assert runner == {"n_envs": 2} and kwargs == {"policy": "MlpPolicy", "clip_range": 0.2}


@pytest.mark.parametrize("normalize, message, entry_message", [
    ({"norm_obs": True, "clip": 3}, "unknown key 'Pendulum-v1.normalize.clip' (did you mean 'clip_obs'?)",
     "unknown recipe key 'normalize.clip' (did you mean 'clip_obs'?)"),
    ("yes", "key 'Pendulum-v1.normalize': expected true/false or a mapping, got 'yes'",
     "recipe key 'normalize': expected true/false or a mapping, got 'yes'"),
])
def test_train_refuses_a_bad_normalize_through_the_schemas(tmp_path, normalize, message, entry_message) -> None:
    """The runner has no check of its own: the file's schema refuses the value, and so does a resolved entry's."""
    import yaml
    from stable_baselines3 import PPO

    from robust_rl.train import train

    recipe = tmp_path / "ppo.yaml"
    recipe.write_text(yaml.safe_dump({"Pendulum-v1": {"policy": "MlpPolicy", "n_timesteps": 64,
                                                      "normalize": normalize}}))
    with pytest.raises(RecipeError) as err:
        train(recipe, "Pendulum-v1", out=tmp_path / "runs", progress=False)
    assert message in str(err.value) and "\n" not in str(err.value)
    assert not (tmp_path / "runs").exists()  # refused before a run folder is made
    with pytest.raises(RecipeError) as err:
        split_recipe({"policy": "MlpPolicy", "normalize": normalize}, PPO)
    assert entry_message in str(err.value)
