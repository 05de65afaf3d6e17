"""verify's two modes, with known answers: bit for bit on the entry's platform, statistical on another one.

A re-run is simulated from a committed entry: float noise of the size a change of platform causes (measured by
benchmarks/platform_spread.py), a few chaotic seeds, or a hand edit of one number."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest

from robust_rl.leaderboard.normalise import constants
from robust_rl.leaderboard.reproduce import format_reproduction, reproduction
from robust_rl.platform_info import platform_differences, platform_record

ROOT = Path(__file__).resolve().parents[1]
# frozen protocol-3 entries (tests/data/leaderboard/README.md), not the live board
TRACK = ROOT / "tests" / "data" / "leaderboard" / "LunarLanderContinuous-v3__action-l2l2-h5"
ENTRY = TRACK / "ppo-LunarLanderContinuous-v3.json"
UNIT = constants("LunarLanderContinuous-v3")["r_ref"] - constants("LunarLanderContinuous-v3")["r_low"]


def _entry(platform: dict | None) -> dict:
    e = json.loads(ENTRY.read_text())
    e["platform"] = platform
    return e


def _noisy(e: dict, scale: float, seed: int = 0) -> dict:
    """``e`` with every per-seed return moved by N(0, scale·UNIT) and the worst case recomputed."""
    rng = np.random.default_rng(seed)
    out = copy.deepcopy(e)
    out["clean"]["returns"] = [r + rng.normal(0, scale * UNIT) for r in out["clean"]["returns"]]
    for cell in out["budgets"]:
        for res in cell["attacks"].values():
            res["returns"] = [r + rng.normal(0, scale * UNIT) for r in res["returns"]]
        cell["worst"]["returns"] = list(np.min([res["returns"] for res in cell["attacks"].values()], axis=0))
    return out


def _other_platform() -> dict:
    return {**platform_record(), "processor": "Some Other CPU (cpu family 6, model 85)",
            "blas": ["openblas 0.3.31 SkylakeX"]}


def test_same_platform_is_exact():
    here = platform_record()
    old = _entry(here)
    res = reproduction(old, copy.deepcopy(old))
    assert res["ok"] and res["mode"] == "same platform"
    assert "bit for bit (same platform)" in format_reproduction(res, "e.json")
    moved = copy.deepcopy(old)
    moved["budgets"][0]["attacks"]["mas"]["returns"][3] += 1e-6  # float noise is not tolerated on the same platform
    res = reproduction(old, moved)
    assert not res["ok"] and res["exact"]["differences"][0][0] == "budgets/0/attacks/mas/returns/3"
    assert format_reproduction(res, "e.json").startswith("e.json: NOT reproduced (same platform)")


def test_other_platform_tolerates_rounding_and_says_so():
    old = _entry(_other_platform())
    new = _noisy(_entry(platform_record()), 2e-4)  # about the largest spread a change of platform caused
    res = reproduction(old, new)
    assert res["mode"] == "platform differs" and res["ok"], [c for c in res["cells"] if not c["ok"]]
    text = format_reproduction(res, "e.json")
    assert text.startswith("e.json: statistically consistent (platform differs: processor 'Some Other CPU")
    assert "blas" in text.splitlines()[0] and not res["exact"]["identical"]


def test_an_entry_without_a_platform_is_compared_statistically():
    old = _entry(None)
    assert platform_differences(None) == ["(not recorded)"]
    res = reproduction(old, _noisy(_entry(platform_record()), 1e-4))
    assert res["ok"] and res["mode"] == "platform differs" and "records no platform" in res["platform"]


def test_a_few_chaotic_seeds_pass_but_an_edited_number_fails():
    old = _entry(None)
    new = _noisy(_entry(platform_record()), 1e-5)
    for i in (2, 11):  # two of 20 attack seeds diverge at one budget, in opposite directions
        new["budgets"][1]["attacks"]["las"]["returns"][i] += (-1) ** i * 0.2 * UNIT
    assert reproduction(old, new)["ok"]
    # a submitter turns one failure into a landing at the hardest budget: +0.5 of the range on one seed,
    # with every summary recomputed consistently (what a re-run compares is the per-seed data)
    edited = copy.deepcopy(old)
    cell = edited["budgets"][-1]
    for res in cell["attacks"].values():
        res["returns"][5] += 0.5 * UNIT
    cell["worst"]["returns"][5] += 0.5 * UNIT
    res = reproduction(edited, new)
    bad = {c["cell"] for c in res["cells"] if not c["ok"]}
    assert not res["ok"] and f"B={cell['budget']:g}/worst" in bad
    worst = next(c for c in res["cells"] if c["cell"] == f"B={cell['budget']:g}/worst")
    assert worst["seeds_beyond_tolerance"] == [old["seeds"]["attack"][5]]  # it names the edited seed


def test_inputs_must_match_on_any_platform():
    old = _entry(None)
    new = _noisy(_entry(platform_record()), 1e-5)
    new["seeds"]["attack"] = [s + 1 for s in new["seeds"]["attack"]]
    res = reproduction(old, new)
    assert not res["ok"] and res["inputs"]["differences"][0][0].startswith("seeds/attack")
    assert "inputs that no platform changes differ" in format_reproduction(res, "e.json")


@pytest.mark.parametrize("shift", [0.03, -0.03])
def test_a_systematic_shift_fails_even_when_each_seed_is_small(shift):
    """Every seed moved by 0.03 of the range: beyond the per-seed tolerance and the mean-shift bound."""
    old = _entry(None)
    new = copy.deepcopy(old)
    new["clean"]["returns"] = [r + shift * UNIT for r in new["clean"]["returns"]]
    res = reproduction(old, new)
    clean = next(c for c in res["cells"] if c["cell"] == "clean")
    assert not res["ok"] and not clean["ok"] and clean["within"] == 0.0


def test_a_quick_entry_of_three_seeds_is_compared_seed_by_seed():
    """Quick entries have 3 attack seeds: the per-seed check still runs, and the report prints."""
    old = json.loads((TRACK / "ppo-las-LunarLanderContinuous-v3.json").read_text())
    assert old["quick"] and len(old["seeds"]["attack"]) == 3
    res = reproduction(old, _noisy(old, 1e-5))
    assert res["ok"] and all(c["within"] == 1.0 for c in res["cells"])
    assert "statistically consistent" in format_reproduction(res, "q.json")
    edited = copy.deepcopy(old)
    edited["clean"]["returns"][1] += 0.05 * UNIT  # one of three clean seeds edited
    res = reproduction(edited, _noisy(old, 1e-5))
    assert not res["ok"] and "NOT reproduced" in format_reproduction(res, "q.json")
