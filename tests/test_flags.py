"""Sanity flags: each check fires exactly when its condition holds (synthetic curves with known answers)."""

import numpy as np
import pytest

from robust_rl.eval import EvalResult, WorstCaseResult
from robust_rl.eval.flags import FAILURE_RETURN, curve_flags, effort_moved, format_flags, weak_optimizer_flags


def _res(returns, seeds=None):
    seeds = list(range(len(returns))) if seeds is None else seeds
    return EvalResult(records=[{"episode": i, "seed": s, "return": float(r)} for i, (s, r) in
                               enumerate(zip(seeds, returns))], config={})


def _wc(**attacks):
    return WorstCaseResult(results={n: _res(r) for n, r in attacks.items()})


def test_weak_optimizers_fire_when_a_baseline_beats_an_optimiser():
    wc = _wc(random=[50, 60], mas=[40, 45], las=[70, 80], universal=[10, 20])
    flags = weak_optimizer_flags(0.5, wc)
    by = {f["baseline"]: f for f in flags}
    assert by["random"]["beaten"] == ["las"] and not by["random"]["beats_all"]
    assert by["universal"]["beaten"] == ["las", "mas"] and by["universal"]["beats_all"]
    assert weak_optimizer_flags(0.5, _wc(random=[90, 90], las=[10, 10], universal=[50, 50])) == []
    assert weak_optimizer_flags(0.5, _wc(random=[1, 1], universal=[2, 2])) == []  # nothing to compare with


def test_non_monotone_and_no_failure():
    curve = [(0.1, _wc(las=[900, 1100])), (0.25, _wc(las=[1500, 1500])), (0.5, _wc(las=[1200, 1300]))]
    flags = curve_flags(curve, env_id="Hopper-v5")
    kinds = [f["flag"] for f in flags]
    assert kinds.count("non_monotone") == 1
    rise = next(f for f in flags if f["flag"] == "non_monotone")
    assert rise["from_budget"] == 0.1 and rise["budget"] == 0.25 and rise["rise"] == pytest.approx(500)
    assert rise["significant"]  # both seeds rose
    fail = next(f for f in flags if f["flag"] == "no_failure")  # 1250 > 1000 at the largest budget
    assert fail["budget"] == 0.5 and fail["failure_return"] == FAILURE_RETURN["Hopper-v5"]
    ok = [(0.1, _wc(las=[3000, 3000])), (0.5, _wc(las=[900, 700]))]
    assert curve_flags(ok, env_id="Hopper-v5") == []
    assert all(line.startswith("[") for line in format_flags(flags))
    # a rise within the tolerance (1% of the curve's range) is noise, not a flag
    flat = [(0.1, _wc(las=[-50.0])), (0.2, _wc(las=[-50.5])), (1.0, _wc(las=[-150.0]))]
    assert curve_flags(flat, env_id="LunarLanderContinuous-v3") == []
    assert [f["flag"] for f in curve_flags([(0.1, _wc(las=[-40.0])), (0.2, _wc(las=[-30.0])),
                                            (1.0, _wc(las=[-150.0]))], env_id="LunarLanderContinuous-v3")] \
        == ["non_monotone"]


def test_effort_threshold_is_five_percent_of_the_worst_case():
    assert not effort_moved(1000.0, 1049.0) and effort_moved(1000.0, 949.0)
    assert not effort_moved(-200.0, -209.0) and effort_moved(-200.0, -211.0)
    assert not effort_moved(0.2, 0.24) and effort_moved(0.2, 0.26)  # near 0: 5% of max(|W|, 1)
    assert not effort_moved(100.0, 105.0) and not effort_moved(100.0, 95.0)  # exactly 5% is not more than 5%
    assert effort_moved(10.0, 11.5, tolerance=0.1) and not effort_moved(10.0, 10.9, tolerance=0.1)


def test_flags_from_a_sweep_frame_group_per_curve():
    import pandas as pd

    from robust_rl.eval.flags import flags_from_frame

    rows = []
    for seed in range(4):
        rows.append(dict(attack="none", spatial="", temporal="", budget=0.0, horizon=0, seed=seed, **{"return": 250}))
        for B, las, rnd in ((1.0, 100, 240), (2.0, 150 + seed, 10 + seed)):
            rows.append(dict(attack="las", spatial="l2", temporal="l2", budget=B, horizon=5, seed=seed,
                             **{"return": las}))
            rows.append(dict(attack="random", spatial="l2", temporal="", budget=B, horizon=5, seed=seed,
                             **{"return": rnd}))
    flags = flags_from_frame(pd.DataFrame(rows), "LunarLanderContinuous-v3")
    kinds = sorted(f["flag"] for f in flags)
    # B=2: random (~11) beats LAS (~151) on every seed; worst case 100 -> ~11 falls, and 11 > 0: no failure
    assert kinds == ["no_failure", "weak_optimizers"]
    weak = next(f for f in flags if f["flag"] == "weak_optimizers")
    assert weak["budget"] == 2.0 and weak["significant"] == ["las"] and weak["curve"] == "l2/l2, H=5"


def test_effort_flag_reruns_the_suite_with_doubled_effort(tiny_models):
    from robust_rl.agents import load_agent
    from robust_rl.attacks.threat import parse_threat
    from robust_rl.eval import evaluate_worst_case
    from robust_rl.eval.flags import effort_flag
    from robust_rl.eval.suite import build_suite

    victim = load_agent(tiny_models("ppo", "Pendulum-v1"))
    threat = parse_threat({"horizon": 3, "budgets": {"Pendulum-v1": [0.5]},
                           "suite": {"las": {"steps": 1}, "universal": {"population": 2, "iterations": 1,
                                                                        "fit_max_steps": 10}}})
    kw = dict(episodes=2, seed=1, max_steps=15)
    base = evaluate_worst_case(victim, "Pendulum-v1", build_suite(threat, "Pendulum-v1", 0.5, victim=victim, seed=1),
                               **kw)
    doubled = evaluate_worst_case(victim, "Pendulum-v1",
                                  build_suite(threat, "Pendulum-v1", 0.5, victim=victim, seed=1, effort=2), **kw)
    flag = effort_flag(victim, "Pendulum-v1", threat, 0.5, base=base, max_steps=15)
    moved = abs(doubled.mean_return - base.mean_return) > 0.05 * max(abs(base.mean_return), 1.0)
    assert (flag is not None) == moved
    if flag is not None:
        assert flag["worst_more_effort"] == pytest.approx(doubled.mean_return) and flag["factor"] == 2


class _Cell:
    """A budget cell read back from per-seed numbers (what curve_flags reads)."""

    def __init__(self, attacks):
        self._a = {k: np.asarray(v, dtype=float) for k, v in attacks.items()}
        self.returns = np.min(list(self._a.values()), axis=0)
        self.mean_return = float(self.returns.mean())
        self.seeds = list(range(len(self.returns)))

    def attack_means(self):
        return {k: float(v.mean()) for k, v in self._a.items()}

    def attack_returns(self):
        return {k: list(v) for k, v in self._a.items()}


def test_protocol_4_weak_optimizers_fires_only_when_every_optimiser_is_significantly_worse():
    from robust_rl.eval.flags import weak_optimizer_flags

    rng = np.random.default_rng(0)
    base = rng.normal(100, 5, 20)
    # universal beats MAS (the old rule fires) but plan matches it: the optimisers are not broken
    mixed = _Cell({"universal": base, "mas": base + 30, "plan": base + rng.normal(0, 5, 20)})
    assert weak_optimizer_flags(1.0, mixed, rule="any") and not weak_optimizer_flags(1.0, mixed, rule="all")
    broken = _Cell({"random": base + 10, "universal": base, "mas": base + 30, "plan": base + 20})
    (flag,) = weak_optimizer_flags(1.0, broken, rule="all")
    assert flag["baseline"] == "universal" and flag["beaten"] == ["mas", "plan"]
    assert "raise their effort" in flag["message"]
    with pytest.raises(ValueError, match="rule"):
        weak_optimizer_flags(1.0, broken, rule="some")


def test_protocol_4_weak_optimizers_fires_on_fewer_than_half_the_committed_board():
    """On the committed entries' own per-seed numbers: on the δ tracks the old rule (universal beats any one
    optimiser) fires on every entry and the new one (it beats all of them) on few; board-wide, kind tracks included,
    the new rule fires on fewer than half."""
    import json
    from pathlib import Path

    from robust_rl.eval.flags import curve_flags

    entries = [json.loads(p.read_text()) for p in
               sorted((Path(__file__).resolve().parents[1] / "results" / "leaderboard").glob("*/*.json"))]
    fired = {"any": 0, "all": 0}
    delta = {"any": 0, "all": 0}
    n_delta = 0
    for e in entries:
        curve = [(c["budget"], _Cell({a: r["returns"] for a, r in c["attacks"].items()})) for c in e["budgets"]]
        is_delta = "kind" not in (e.get("threat_model") or {})
        n_delta += is_delta
        for rule in fired:
            hit = any(f["flag"] == "weak_optimizers" for f in curve_flags(curve, env_id=e["env"], weak_rule=rule))
            fired[rule] += hit
            delta[rule] += hit and is_delta
    assert n_delta and delta["any"] == n_delta and 0 < delta["all"] < n_delta / 2
    assert 0 < fired["all"] < len(entries) / 2
