"""Threat files checked by their JSON Schema (robust_rl.attacks.threat_schema): one-line errors naming the file and
the key, every shipped file valid and loaded exactly as before the schema."""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path

import pytest
import yaml

from robust_rl.attacks.kinds import KindThreat, parse_kind_threat
from robust_rl.attacks.order import ATTACK_ORDER
from robust_rl.attacks.threat import ThreatModel, load_threat, parse_threat
from robust_rl.attacks.threat_schema import (
    KIND_SCHEMA,
    KINDS,
    NORMS,
    SUITE_ATTACKS,
    SUITES,
    TEMPORAL_NORMS,
    _allowed_options,
    additive_schema,
    threat_schema,
)
from robust_rl.errors import UserError
from robust_rl.spec_schema import problem

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = sorted((ROOT / "attacks").glob("*.yaml")) + sorted((ROOT / "robust_rl/leaderboard/history").glob("*.yaml"))

#: What every shipped threat file loaded to before the schema (at 7ed851c, the hand-written checks): its class and
#: sha256(repr(threat with source="")) cut to 16 digits. The repr spells every field, int vs float, tuple vs list
#: and the order of every mapping. A shipped file changed on purpose is re-recorded here (print
#: ``_digest(load_threat(path))``); a digest that changes with no file changed is a change of the loader.
LOADED_BEFORE = [
    ("attacks/action-l2l2-h5.yaml", "ThreatModel", "2572df704af45be1"),
    ("attacks/coupled.yaml", "KindThreat", "a4d5330a3391a78e"),
    ("attacks/faults.yaml", "KindThreat", "cdea1695d0a2e37a"),  # + suite learned (the trained onset trigger)
    ("attacks/nr-mdp.yaml", "KindThreat", "4c74eeb34f50521a"),
    ("attacks/paper-l1l1-h10.yaml", "ThreatModel", "ffae95992d3aa904"),
    ("attacks/paper-l1l1-h5.yaml", "ThreatModel", "a2955440b8b73e7a"),
    ("attacks/paper-l1l2-h10.yaml", "ThreatModel", "b1a701b3f5ec1f3e"),
    ("attacks/paper-l1l2-h5.yaml", "ThreatModel", "466551505c835893"),
    ("attacks/paper-l2l1-h10.yaml", "ThreatModel", "0efb87efe2c05f67"),
    ("attacks/paper-l2l1-h5.yaml", "ThreatModel", "01b17c2a4f752be6"),
    ("attacks/paper-l2l2-h10.yaml", "ThreatModel", "a9ba9c9856a32622"),
    ("attacks/paper-l2l2-h5.yaml", "ThreatModel", "8223fe5ccdf2f2b3"),
    ("attacks/pr-mdp.yaml", "KindThreat", "2ff3b4bc0b613259"),
    ("robust_rl/leaderboard/history/action-l2l2-h5.protocol-3.yaml", "ThreatModel", "8e3db3c014660518"),
]


def _digest(threat) -> str:
    return hashlib.sha256(repr(dataclasses.replace(threat, source="")).encode()).hexdigest()[:16]


def _raw(path: Path):
    return yaml.safe_load(path.read_text())


# -- valid files: the same objects as before -----------------------------------------------------------------------
@pytest.mark.parametrize("rel,cls,digest", LOADED_BEFORE, ids=[r for r, _, _ in LOADED_BEFORE])
def test_shipped_threats_load_to_what_they_loaded_to_before(rel, cls, digest) -> None:
    threat = load_threat(ROOT / rel)
    assert type(threat).__name__ == cls
    assert _digest(threat) == digest
    if rel.startswith("attacks/"):
        assert threat.source == rel
        assert load_threat(Path(rel).stem) == threat  # by name too


def test_the_pin_covers_every_shipped_file_and_a_field_by_hand() -> None:
    assert [str(p.relative_to(ROOT)) for p in SHIPPED] == [r for r, _, _ in LOADED_BEFORE]
    main = load_threat("action-l2l2-h5")
    assert main.budgets["Hopper-v5"] == (0.05, 0.1, 0.25, 0.5)
    assert main.suite["plan_universal"] == {"candidates": 4, "iterations": 1, "tail": 120, "replan_every": 5}
    faults = load_threat("faults")
    assert faults.budgets["Hopper-v5"]["stuck"] == (1, 2) and type(faults.budgets["Hopper-v5"]["stuck"][0]) is int
    assert faults.params["onsets"] == (0, 50, 150, 300)


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_shipped_threats_conform_to_the_schema(path) -> None:
    raw = _raw(path)
    assert problem(raw, threat_schema()) is None
    assert problem(raw, KIND_SCHEMA if "kind" in raw else additive_schema()) is None
    # and the schema refuses something about each of them: a typo of a key it has
    key = next(k for k in ("horizon", "onsets", "step_bound", "budgets") if k in raw)
    bad = {**{k: v for k, v in raw.items() if k != key}, key[:-1]: raw[key]}
    assert f"unknown key {key[:-1]!r} (did you mean {key!r}?)" in problem(bad, threat_schema())


def test_the_spellings_the_loader_always_read_still_load() -> None:
    """Known answers recorded before the schema: norms as norm_name reads them, attack names in any case, one budget
    for a grid, budgets as text (YAML 1.1 reads 1e-3 as one), a list for a suite, null for no options."""
    t = parse_threat({"spatial": "L2", "temporal": " l1 ", "horizon": 3})
    assert (t.spatial, t.temporal, t.horizon) == ("l2", "l1", 3)
    assert (parse_threat({"spatial": 2, "temporal": 1}).spatial, parse_threat({"spatial": "inf"}).spatial) == \
        ("l2", "linf")
    assert parse_threat({"budgets": {"Hopper-v5": ["1e-3", "0.5", 2]}}).budgets == {"Hopper-v5": (0.001, 0.5, 2.0)}
    assert parse_threat({"budgets": {"Hopper-v5": 0.5}}).budgets == {"Hopper-v5": (0.5,)}
    assert parse_threat({"suite": ["random", "LAS"]}).suite == {"random": {}, "las": {}}
    assert parse_threat({"suite": {"MAS": {"steps": 3}, "plan": None}}).suite == {"mas": {"steps": 3}, "plan": {}}
    assert parse_threat({"budgets": None, "suite": None}) == ThreatModel(name="threat")
    pr = parse_threat({"kind": "pr-mdp", "budgets": {"Hopper-v5": 0.5}, "suite": ["random", "Universal"]})
    assert isinstance(pr, KindThreat) and pr.budgets == {"Hopper-v5": (0.5,)}
    assert pr.suite == {"random": {}, "universal": {}}
    faults = parse_kind_threat({"kind": "faults", "budgets": {"Hopper-v5": {"stuck": 2.0, "gain": [0, 1]}},
                                "suite": {"random": None}, "onsets": 5})
    assert faults.budgets == {"Hopper-v5": {"stuck": (2,), "gain": (0.0, 1.0)}} and faults.params == {"onsets": (5,)}
    coupled = parse_kind_threat({"kind": "coupled", "budgets": {"Hopper-v5": [0.1]}, "suite": {"random": {}},
                                 "step_bound": {"Hopper-v5": [0.2], "Walker2d-v5": 0.3}})
    assert coupled.params == {"spatial": "l2", "initial": "free", "relative": False,
                              "step_bound": {"Hopper-v5": 0.2, "Walker2d-v5": 0.3}}


# -- the names come from the code ----------------------------------------------------------------------------------
def test_the_schema_takes_its_names_from_the_code() -> None:
    assert NORMS == ("l1", "l2", "linf") and TEMPORAL_NORMS == ("l1", "l2")
    assert SUITE_ATTACKS == ATTACK_ORDER[1:] and "none" not in SUITE_ATTACKS
    props = additive_schema()["properties"]
    assert props["spatial"]["enum"] == ["l1", "l2", "linf"] and props["temporal"]["enum"] == ["l1", "l2"]
    entries = props["suite"]["else"]["properties"]
    assert list(entries) == list(SUITE_ATTACKS)
    for attack, entry in entries.items():  # the registry's constructor keywords, as the hand check had them
        assert set(entry["properties"]) == _allowed_options(attack)
    assert "steps" in entries["mas"]["properties"] and "budget" not in entries["las"]["properties"]
    assert KIND_SCHEMA["properties"]["kind"]["enum"] == list(KINDS) == ["pr-mdp", "nr-mdp", "faults", "coupled"]
    for branch, kind in zip(KIND_SCHEMA["allOf"], KINDS):
        assert list(branch["then"]["properties"]["suite"]["else"]["properties"]) == list(SUITES[kind])


def test_the_schemas_are_valid_draft_2020_12() -> None:
    from jsonschema import Draft202012Validator

    for schema in (threat_schema(), additive_schema(), KIND_SCHEMA):
        Draft202012Validator.check_schema(schema)


# -- bad files: one line naming the file and the key ----------------------------------------------------------------
MAIN = "budgets: {Hopper-v5: [0.1, 0.5]}\nsuite: {random: {}, mas: {steps: 5}}\n"
PR = "kind: pr-mdp\nbudgets: {Hopper-v5: [0.1, 0.5]}\nsuite: {random: {}}\n"
COUPLED = "kind: coupled\nbudgets: {Hopper-v5: [0.1]}\nstep_bound: {Hopper-v5: 0.2}\nsuite: {random: {}}\n"


@pytest.mark.parametrize("text,message", [
    (MAIN + "horizn: 5\n",
     "threat model in x.yaml: unknown key 'horizn' (did you mean 'horizon'?); allowed: budgets, description, horizon,"),
    ("budgets: '0.1, 0.5'\n",
     "key 'budgets': expected a mapping env id -> list of budgets, got '0.1, 0.5'"),
    ("budgets: {Hopper-v5: '0.1 0.5'}\n", "budgets.Hopper-v5 must be a number, got '0.1 0.5'"),
    ("budgets: {Hopper-v5: [0.1, -0.5]}\n", "key 'budgets.Hopper-v5[1]': -0.5 is less than the minimum of 0"),
    ("budgets: {Hopper-v5: [true]}\n", "key 'budgets.Hopper-v5[0]': expected a budget (a number >= 0), got True"),
    ("budgets: {Hopper-v5: []}\n", "key 'budgets.Hopper-v5' is empty; give at least one value"),
    ("budgets: {Hopper-v5: [0.5, 0.1]}\n", "budgets.Hopper-v5 must increase strictly, got [0.5, 0.1]"),
    ("budgets: {Hoper-v5: [0.5]}\n", "budgets: unknown env id 'Hoper-v5'; did you mean Hopper-v5"),
    (MAIN + "horizon: 0\n", "key 'horizon': 0 is less than the minimum of 1"),
    (MAIN + "horizon: 2.5\n", "key 'horizon': expected a whole number >= 1, got 2.5"),
    (MAIN + "spatial: l3\n", "key 'spatial': 'l3'; use one of l1, l2, linf"),
    (MAIN + "temporal: linf\n", "key 'temporal': 'linf'; use one of l1, l2"),
    (MAIN + "step_budget: B/sqrt(H)\n", "key 'step_budget': 'B/sqrt(H)'; use one of window, B/H"),
    (MAIN + "relative: yes please\n", "key 'relative': expected true or false, got 'yes please'"),
    ("suite: {fgsm: {}}\n", "unknown key 'suite.fgsm'; the suite's attacks are random, mas, las, universal, plan, "),
    ("suite: {plann: {}}\n", "unknown key 'suite.plann' (did you mean 'plan'?)"),
    ("suite: [random, fgsm]\n", "key 'suite[1]': 'fgsm'; use one of random, mas, las"),
    ("suite: {mas: {stepz: 3}}\n", "unknown key 'suite.mas.stepz' (did you mean 'steps'?); allowed: fd_eps,"),
    ("suite: {mas: 3}\n", "key 'suite.mas': expected a mapping of options"),
    ("- 1\n- 2\n", "threat model in x.yaml: expected a mapping of threat keys, got [1, 2]"),
    (PR + "horizon: 5\n", "threat in x.yaml: unknown key 'horizon'; allowed for kind pr-mdp: budgets, description, "),
    (PR.replace("pr-mdp", "pr"), "threat in x.yaml: key 'kind': 'pr'; use one of pr-mdp, nr-mdp, faults, coupled"),
    (PR.replace("0.5]", "1.5]"), "key 'budgets.Hopper-v5[1]': 1.5 is greater than the maximum of 1"),
    (PR.replace("{random: {}}", "{mas: {}}"), "unknown key 'suite.mas'; a pr-mdp suite takes random, universal, "
                                              "learned, plan; anything else does not apply to pr-mdp"),
    (PR.replace("{random: {}}", "{random: {steps: 3}}"), "unknown key 'suite.random.steps'; random under pr-mdp "
                                                         "takes no options"),
    (PR.replace("suite: {random: {}}\n", ""), "key 'suite' is missing; list its attacks"),
    ("kind: faults\nbudgets: {Hopper-v5: {stick: [1]}}\nsuite: {random: {}}\n",
     "unknown key 'budgets.Hopper-v5.stick' (did you mean 'stuck'?); the faults are stuck, drop, delay, gain"),
    ("kind: faults\nbudgets: {Hopper-v5: {drop: [1.5]}}\nsuite: {random: {}}\n",
     "key 'budgets.Hopper-v5.drop[0]': expected a whole number in [1, inf], got 1.5"),
    ("kind: faults\nbudgets: {Hopper-v5: {drop: [1]}}\nsuite: {random: {}}\nonsets: [-1]\n",
     "key 'onsets[0]': -1 is less than the minimum of 0"),
    (COUPLED + "spatial: l1\n", "key 'spatial': 'l1'; use one of l2, linf"),
    (COUPLED + "initial: one\n", "key 'initial': 'one'; use one of free, zero"),
    (COUPLED + "step_bnd: 1\n", "unknown key 'step_bnd' (did you mean 'step_bound'?); allowed for kind coupled:"),
    (COUPLED.replace("step_bound: {Hopper-v5: 0.2}\n", ""), "key 'step_bound' is missing; give b per env"),
    (COUPLED.replace("Hopper-v5: 0.2", "Walker2d-v5: 0.2"),  # a cross-field rule: kept in the parser
     "step_bound has no b for Hopper-v5; give one per env of budgets"),
])
def test_bad_threat_files_name_the_file_and_the_key(tmp_path, text, message) -> None:
    path = tmp_path / "x.yaml"
    path.write_text(text)
    with pytest.raises(UserError) as err:
        load_threat(path)
    line = str(err.value).replace(str(path), "x.yaml")
    assert message in line and "\n" not in line and "x.yaml" in line


def test_a_shipped_file_with_a_typo_names_its_shipped_path(tmp_path, monkeypatch) -> None:
    """Bare names resolve to ./attacks/<name>.yaml first: the message names it as the shipped files are named."""
    (tmp_path / "attacks").mkdir()
    text = (ROOT / "attacks" / "paper-l1l1-h5.yaml").read_text().replace("horizon: 5", "horizn: 5")
    (tmp_path / "attacks" / "paper-l1l1-h5.yaml").write_text(text)
    monkeypatch.chdir(tmp_path)
    with pytest.raises(UserError, match=r"^threat model in \S*paper-l1l1-h5\.yaml: unknown key 'horizn' \(did you "
                                        r"mean 'horizon'\?\)"):
        load_threat("paper-l1l1-h5")
