"""The in-loop adversary block and its ATLA options checked by JSON Schemas: one line naming the key and the fix."""

from __future__ import annotations

import inspect
from pathlib import Path

import pytest

from robust_rl.errors import UserError
from robust_rl.spec_schema import problem
from robust_rl.train.adversarial import ADVERSARY_SCHEMA, build_attack
from robust_rl.train.alternating import ATLA_SCHEMA, UNIVERSAL_FIT_KEYS, atla_options

ROOT = Path(__file__).resolve().parents[1]


def _blocks():
    import yaml

    for path in sorted((ROOT / "train").glob("*.yaml")):
        for env, entry in yaml.safe_load(path.read_text()).items():
            if isinstance(entry, dict) and isinstance(entry.get("adversary"), dict):
                yield pytest.param(entry["adversary"], id=f"{path.name}:{env}")


@pytest.mark.parametrize("block", list(_blocks()))
def test_shipped_adversary_blocks_conform(block) -> None:
    assert problem(block, ADVERSARY_SCHEMA) is None
    assert problem(block.get("atla"), ATLA_SCHEMA) is None
    for spec in block.get("eval_attacks") or []:
        assert problem(spec, ADVERSARY_SCHEMA) is None


@pytest.mark.parametrize("cfg, message", [
    ({"attack": "las", "budget": 1, "horizn": 3}, "adversary: unknown key 'horizn' (did you mean 'horizon'?); "),
    ({"attack": "las", "budget": "abc"}, "adversary: key 'budget': expected a number (YAML reads 1e-3 as text"),
    ({"attack": "las", "budget": 1, "horizon": "5"}, "adversary: key 'horizon': expected a whole number"),
    ({"attack": "las", "budget": 1, "hold": "yes"}, "adversary: key 'hold': expected true or false or null, got 'yes'"),
    ({"attack": "las", "budget": 1, "eval_attacks": {"attack": "mas"}}, "adversary: key 'eval_attacks': expected a "
                                                                         "list of attack mappings"),
    ([1], "adversary: expected a mapping (attack, budget, ...), got [1]"),
])
def test_bad_adversary_blocks_are_one_line(cfg, message) -> None:
    with pytest.raises(UserError) as err:
        build_attack(cfg)
    assert str(err.value).startswith(message) and "\n" not in str(err.value)


@pytest.mark.parametrize("atla, message", [
    ({"agent_rolouts": 2}, "adversary.atla: unknown key 'agent_rolouts' (did you mean 'agent_rollouts'?); allowed: "),
    ({"weights": {"lass": 1}}, "adversary.atla: unknown key 'weights.lass' (did you mean 'las'?); the members are "),
    ({"universal": {"populaton": 3}}, "adversary.atla: unknown key 'universal.populaton' (did you mean 'population'?)"),
    ({"bias": {"radius": "big"}}, "adversary.atla: key 'bias.radius': 'big'; use one of full, uniform"),
    ({"ramp_frac": "half"}, "adversary.atla: key 'ramp_frac': expected a number"),
    ({"las": None}, "adversary.atla: key 'las': expected a mapping of LAS options, got None"),
    ([2], "adversary.atla: expected a mapping of options, got [2]"),
    ({"ramp_frac": 1.5}, "adversary.atla.ramp_frac must be in (0, 1], got 1.5"),  # ranges stay in atla_options
    ({"agent_rollouts": 2.0}, "adversary.atla.agent_rollouts must be an integer >= 1, got 2.0"),
])
def test_bad_atla_options_are_one_line(atla, message) -> None:
    with pytest.raises(UserError) as err:
        atla_options({"atla": atla})
    assert str(err.value).startswith(message) and "\n" not in str(err.value)


def test_atla_universal_keys_are_the_fits_own() -> None:
    from robust_rl.eval.universal_fit import fit_universal

    params = set(inspect.signature(fit_universal).parameters)
    set_by_the_callback = {"victim", "env_id", "budget", "horizon", "spatial", "temporal", "fit_seed", "seed",
                           "progress"}
    assert set(UNIVERSAL_FIT_KEYS) == params - set_by_the_callback
