"""benchmarks/external_eval.py: the plan it runs is the suite's plan with only the overrides changed, and what it
writes is an evaluation ``leaderboard add-evaluation`` accepts for the entry it names."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from robust_rl.attacks import make_attack

BENCH = Path(__file__).parents[1] / "benchmarks"


@pytest.fixture(scope="module")
def ext():
    sys.path.insert(0, str(BENCH))  # external_eval imports plan_curve from beside it
    try:
        spec = importlib.util.spec_from_file_location("external_eval", BENCH / "external_eval.py")
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        yield mod
    finally:
        sys.path.remove(str(BENCH))


def _base():
    return make_attack("plan", budget=0.25, horizon=5, spatial="l2", temporal="l2", candidates=3, iterations=2,
                       tail=12, replan_every=5, seed=7, steps=9, step_size=2.0,
                       universal=np.array([[0.0, 0.1, -0.05]]))


def test_without_overrides_the_variant_is_the_suite_plan(ext) -> None:
    base = _base()
    assert ext.plan_variant(base).config() == base.config()


def test_overrides_change_exactly_their_keys(ext) -> None:
    base = _base()
    got = ext.plan_variant(base, value="critic", replan_every=2, warm_mean=True).config()
    want = dict(base.config())
    want.update(value="critic", replan_every=2, warm_mean=True)
    assert got == want
    assert got["candidates"] == 3 and got["tail"] == 12 and got["seed"] == 7 and got["steps"] == 9


def test_the_committed_evaluation_fits_its_entry() -> None:
    from robust_rl.leaderboard.entry import check_evaluation, load_entry
    from robust_rl.leaderboard.external import read_evaluation

    root = Path(__file__).parents[1]
    entry = load_entry(root / "results/leaderboard/Hopper-v5__action-l2l2-h5/ppo-Hopper-v5.json")
    ev = read_evaluation(root / "results/leaderboard-external/ppo-Hopper-v5-plan-critic.json")
    check_evaluation(entry, ev)  # raises on a seed, budget or return that does not fit
    recorded = entry["external_evaluations"][0]
    assert recorded["budgets"] == [{"budget": c["budget"], "returns": c["returns"]} for c in ev["budgets"]]
