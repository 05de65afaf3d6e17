"""Budgets beyond the action box saturate: the attack equals the one at the box's diameter (per step) or
diameter · H^{1/p_t} (per window), bit for bit, and never produces a non-finite iterate."""

import math

import gymnasium as gym
import numpy as np
import pytest

from robust_rl.agents import load_agent
from robust_rl.attacks import LAS, MAS, RandomAttack
from robust_rl.cli import main
from robust_rl.eval import evaluate

BOX = gym.spaces.Box(low=np.array([-2.0, -1.0]), high=np.array([2.0, 3.0]))  # diameters: l1 8, l2 √32, linf 4


@pytest.mark.parametrize("p,diameter", [(1, 8.0), (2, math.sqrt(32.0)), ("inf", 4.0)])
def test_effective_budget_saturates_at_the_box(p, diameter):
    for cls in (MAS, RandomAttack):
        attack = cls(budget=1e308, spatial_p=p)
        attack.reset(3, BOX)
        assert attack.effective_budget == pytest.approx(diameter)
        small = cls(budget=0.5, spatial_p=p)
        small.reset(3, BOX)
        assert small.effective_budget == 0.5  # below the box: untouched
    rel = MAS(budget=7.0, spatial_p=p, relative=True)  # 7 diameters -> one diameter
    rel.reset(1, BOX)
    assert rel.effective_budget == pytest.approx(diameter)
    for pt, factor in ((1, 5.0), (2, math.sqrt(5.0))):
        las = LAS(budget=1e308, horizon=5, spatial_p=p, temporal_p=pt)
        las.reset(2, BOX)
        assert las.effective_budget == pytest.approx(diameter * factor)
        assert np.allclose(las.remaining, diameter * factor)


def _same(a, b):
    keys = ("return", "length", "spent_l1", "spent_l2", "max_window_norm", "clip_loss")
    return [[r[k] for k in keys] for r in a.records] == [[r[k] for k in keys] for r in b.records]


@pytest.mark.parametrize("kind", ["mas", "las"])
def test_huge_budget_is_the_attack_at_the_box(tiny_models, kind):
    victim = load_agent(tiny_models("ppo", "Pendulum-v1"))
    diameter = 4.0  # Pendulum: one torque in [-2, 2]
    if kind == "mas":
        def make(b):
            return MAS(budget=b, steps=3, seed=1)
        cap = diameter
    else:
        def make(b):
            return LAS(budget=b, horizon=3, steps=3, seed=1)
        cap = diameter * math.sqrt(3.0)
    kw = {"episodes": 2, "seed": 3, "max_steps": 25}
    huge = evaluate(victim, "Pendulum-v1", make(1e308), **kw)
    at_box = evaluate(victim, "Pendulum-v1", make(cap), **kw)
    assert _same(huge, at_box)
    for r in huge.records:
        assert all(math.isfinite(r[k]) for k in ("return", "spent_l2", "clip_loss"))
        assert r["max_window_norm"] <= cap * (1 + 1e-12)
        assert r["spent_l2"] <= diameter * math.sqrt(r["length"]) * (1 + 1e-12)  # at most the box each step


def test_cli_budget_1e308_saturates(tiny_models, tmp_path, capsys):
    out = tmp_path / "r.json"
    code = main(["attack", "--agent", str(tiny_models("ppo", "Pendulum-v1")), "--env", "Pendulum-v1",
                 "--attack", "las", "--budget", "1e308", "--horizon", "2", "--steps", "2", "--episodes", "1",
                 "--no-progress", "--json", str(out)])
    assert code == 0, capsys.readouterr().err
