"""LAS's look-ahead brought by the real step (``envs/_lookahead.py``): the spare copies' look-aheads equal a
``rollout`` request on an env stepped the same way, and LAS gives the same numbers on every look-ahead path."""

from __future__ import annotations

import numpy as np
import pytest

import robust_rl.envs.virtual as virtual
from robust_rl.agents import load_agent
from robust_rl.attacks import make_attack
from robust_rl.attacks.policy_spec import policy_spec
from robust_rl.envs import make_env
from robust_rl.envs.remote import RemoteEnv
from robust_rl.envs.rollout import nominal_rollouts
from robust_rl.envs.snapshot import exact_layer
from robust_rl.eval import evaluate

LANDER = "LunarLanderContinuous-v3"
# look-ahead lengths of two windows (H = 5) and whether the step after wants one (the spare is forked or not)
PATTERN = [(3, True), (2, True), (1, False), (0, True), (4, True), (3, True), (2, True), (1, False), (0, True),
           (4, True), (3, True)]


@pytest.fixture(scope="module")
def lander():
    return load_agent(f"zoo:ppo-{LANDER}")


def _same(look, ref):
    assert look is not None
    np.testing.assert_array_equal(np.asarray(look[0]), np.asarray(ref[0]))
    np.testing.assert_array_equal(np.asarray(look[1]), np.asarray(ref[1]))
    assert look[2] == ref[2]


def test_lookaheads_from_spares_equal_rollout_requests(lander):
    spec = policy_spec(lander)
    served = RemoteEnv(LANDER)  # the env lives in its server: 'steplook'
    mirrored = make_env(LANDER)  # hybrid: the episode in-process, its mirror server answers 'shadow'
    reference = RemoteEnv(LANDER)  # plain steps; its look-ahead from a 'rollout' request
    obs = [env.reset(seed=4)[0] for env in (served, mirrored, reference)][0]
    layer = exact_layer(mirrored)
    for length, then in PATTERN:
        action = lander.act(obs[None])[0].astype(np.float32) + np.float32(0.3)
        served.rr_arm(length, "t", spec, prefork=then) if length else None
        layer.rr_arm(length, "t", spec, prefork=then, move=True) if length else None
        got = served.step(action)
        mirrored.step(action)
        want = reference.step(action)
        obs = want[0]
        np.testing.assert_array_equal(got[0], want[0])
        assert got[1:4] == want[1:4]
        if length:
            ref = nominal_rollouts([reference], [0], [length], spec)[0]
            _same(served.rr_take_lookahead(length, "t"), ref)
            _same(layer.rr_take_lookahead(length, "t"), ref)
            assert served.rr_take_lookahead(length, "t") is None  # taken once
    assert layer.where == "local"  # the episode itself never left the process
    for env in (served, mirrored, reference):
        env.close()


def _las(lander, monkeypatch, served, served_from=3, **kw):
    monkeypatch.setattr(virtual, "SERVED_LOOKAHEAD", served)
    monkeypatch.setattr(virtual, "SINGLE_SERVED_FROM", served_from)  # one env: its mirror server from this step
    hits = []
    take = RemoteEnv.rr_take_lookahead

    def counted(self, steps, token):
        out = take(self, steps, token)
        hits.append(out is not None)
        return out

    monkeypatch.setattr(RemoteEnv, "rr_take_lookahead", counted)
    res = evaluate(lander, LANDER, make_attack("las", budget=2.0, horizon=5), seed=0, trace=True, **kw)
    return res, sum(hits)


@pytest.mark.parametrize("kw", [{"episodes": 1, "max_steps": 60}, {"episodes": 3, "max_steps": 110}],
                         ids=["one env", "three envs batched"])
def test_las_numbers_do_not_depend_on_the_lookahead_path(lander, monkeypatch, kw):
    before, _ = _las(lander, monkeypatch, False, **kw)
    now, hits = _las(lander, monkeypatch, True, **kw)
    assert hits > 0  # look-aheads did come with the real steps
    assert [r["return"] for r in now.records] == [r["return"] for r in before.records]
    assert [t["delta"] for t in now.traces] == [t["delta"] for t in before.traces]
    assert now.config["virtual_steps"] == before.config["virtual_steps"] > 0


def test_single_env_lookahead_path_is_a_rule_on_the_step_count(lander, monkeypatch):
    """Where one env's look-ahead runs is decided by its step count alone (``SINGLE_SERVED_FROM``, default the
    hybrid env's ``switch_at``), and every choice gives the same numbers: replay forks throughout (never
    served), the mirror server from step 20, and the default (60 steps < switch_at: replay)."""
    layer = exact_layer(make_env(LANDER))
    sims = virtual.EnvListSims([layer])
    layer.reset(seed=0)
    monkeypatch.setattr(virtual, "SINGLE_SERVED_FROM", None)
    assert not sims._serve_single(layer) and sims._serve_single(layer, ahead=layer.switch_at)
    monkeypatch.setattr(virtual, "SINGLE_SERVED_FROM", 5)
    assert not sims._serve_single(layer, ahead=4) and sims._serve_single(layer, ahead=5)
    layer.close()
    kw = {"episodes": 1, "max_steps": 60}
    runs = {}
    for served_from in (10**9, 20, None):
        runs[served_from] = _las(lander, monkeypatch, True, served_from=served_from, **kw)
        monkeypatch.undo()
    (never, _), (mid, hits), (default, _) = runs.values()
    assert hits > 0  # the mirror server did bring look-aheads from step 20 on
    for res in (mid, default):
        assert [r["return"] for r in res.records] == [r["return"] for r in never.records]
        assert [t["delta"] for t in res.traces] == [t["delta"] for t in never.traces]
        assert res.config["virtual_steps"] == never.config["virtual_steps"] > 0
