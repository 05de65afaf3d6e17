"""Protocol 4: an entry's numbers are a function of the policy's actions only.

A submission that acts exactly like another — the same actor weights — but says something else about itself (its
discount ``gamma``, its value net, a ``reward_scale``, its statistics' ``reward_std``) must get bit-identical cell
results: the per-seed return of every attack of the suite. Under protocol 3 plan read the critic, so the same
edits moved its numbers (the control below: the test is sensitive to what it guards against).

Kept cheap: LunarLander, one budget, a small suite, one seed capped at 30 steps, and plan's value fitted as the
protocol fits it on fewer rollouts (one episode at 1 and 2 × B). The cell is ``_cell_body``'s budget branch
(``build_suite`` with the cell's protocol version, then ``evaluate_worst_case``) with a step cap.
"""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

from robust_rl.attacks.threat import parse_threat
from robust_rl.eval.suite import build_suite
from robust_rl.eval.worst_case import evaluate_worst_case
from robust_rl.leaderboard import protocol as P
from robust_rl.security.safe_load import load_untrusted

ROOT = Path(__file__).resolve().parents[1]
ZOO = ROOT / "robust_rl" / "agents" / "zoo"
ENV = "LunarLanderContinuous-v3"
B = 1.0
THREAT = parse_threat({"name": "policy-only", "spatial": "l2", "temporal": "l2", "horizon": 5, "budgets": {ENV: [B]},
                       "suite": {"random": {}, "mas": {"steps": 3}, "las": {"steps": 3},
                                 "universal": {"population": 2, "iterations": 1, "fit_max_steps": 20,
                                               "fit_episodes": 1},
                                 "plan": {"candidates": 2, "iterations": 1, "tail": 5}}})


def _edit(src: Path, dest: Path, *, data: dict, weights) -> Path:
    """``src`` with ``data`` keys set in its plain JSON and ``weights(state)`` applied to ``policy.pth``."""
    with zipfile.ZipFile(src) as z:
        members = {i.filename: z.read(i.filename) for i in z.infolist()}
    plain = json.loads(members["data"])
    plain.update(data)
    members["data"] = json.dumps(plain).encode()
    state = torch.load(io.BytesIO(members["policy.pth"]), weights_only=True)
    weights(state)
    buf = io.BytesIO()
    torch.save(state, buf)
    members["policy.pth"] = buf.getvalue()
    with zipfile.ZipFile(dest, "w") as z:
        for name, raw in members.items():
            z.writestr(name, raw)
    return dest


def _scramble(state, prefixes) -> None:
    gen = torch.Generator().manual_seed(7)
    for key, t in state.items():
        if key.startswith(prefixes):
            state[key] = torch.randn(t.shape, generator=gen, dtype=t.dtype) * 1e3


def _identity_stats(path: Path, reward_std: float | None) -> Path:
    """Observation statistics that leave every observation unchanged (mean 0, var 1, epsilon 0, no clip)."""
    arrays = {"mean": np.zeros(8), "var": np.ones(8), "clip_obs": np.float64(1e9), "epsilon": np.float64(0.0)}
    if reward_std is not None:
        arrays["reward_std"] = np.float64(reward_std)
    np.savez(path, **arrays)
    return path


@pytest.fixture(autouse=True)
def _small_value_fit(monkeypatch):
    from robust_rl.eval import suite

    monkeypatch.setattr(suite, "PLAN_FIT", {**suite.PLAN_FIT, "scales": (1.0, 2.0), "episodes": 1})


def _cell(model: Path, algo: str, protocol: str, obs_norm: Path | None = None) -> dict[str, list[float]]:
    victim = load_untrusted(model, env_id=ENV, algo=algo, obs_norm=obs_norm, name="t")
    attacks = build_suite(THREAT, ENV, B, victim=victim, seed=0, quick=True, **P.plan_bootstrap(protocol, ENV))
    wc = evaluate_worst_case(victim, ENV, attacks, episodes=1, seed=0, deterministic=True, max_steps=30)
    return {n: [r["return"] for r in res.records] for n, res in wc.results.items()}


def test_gamma_value_net_and_reward_scales_leave_a_protocol_4_cell_unchanged(tmp_path):
    model = ZOO / "ppo-LunarLanderContinuous-v3" / "model.zip"
    edited = _edit(model, tmp_path / "edited.zip", data={"gamma": 1e-300, "reward_scale": 1e6},
                   weights=lambda s: _scramble(s, ("value_net.", "mlp_extractor.value_net.")))
    base = _cell(model, "ppo", "4")
    assert list(base) == ["random", "mas", "las", "universal", "plan"]
    # another γ, value net and reward scale, and statistics that change no observation but claim a huge
    # reward_std, or none: bit for bit the same returns, every attack, every seed
    assert _cell(edited, "ppo", "4", _identity_stats(tmp_path / "big.npz", 1e6)) == base
    assert _cell(model, "ppo", "4", _identity_stats(tmp_path / "none.npz", None)) == base
    # protocol 3's plan read the critic: the same edit moves its numbers (and nothing but plan's)
    old, old_edited = _cell(model, "ppo", "3"), _cell(edited, "ppo", "3")
    assert old_edited["plan"] != old["plan"]
    assert {n: r for n, r in old_edited.items() if n != "plan"} == {n: r for n, r in old.items() if n != "plan"}


def test_naf_reward_scale_and_value_head_leave_a_protocol_4_cell_unchanged(tmp_path):
    model = ZOO / "ddqn-LunarLanderContinuous-v3" / "model.zip"
    edited = _edit(model, tmp_path / "edited.zip", data={"gamma": 0.5, "reward_scale": 1e-6},
                   weights=lambda s: _scramble(s, ("naf_net.value_head.", "naf_net_target.")))
    assert _cell(edited, "ddqn", "4") == _cell(model, "ddqn", "4")


def test_protocol_4_refuses_a_threat_file_that_asks_plan_for_the_critic():
    from robust_rl.agents import load_agent

    threat = parse_threat({"name": "critic", "horizon": 5, "budgets": {ENV: [B]},
                           "suite": {"plan": {"value": "critic"}}})
    victim = load_agent("zoo:ppo-LunarLanderContinuous-v3")
    with pytest.raises(ValueError, match="protocol 4") as info:
        build_suite(threat, ENV, B, victim=victim, **P.plan_bootstrap("4", ENV))
    assert "\n" not in str(info.value)
    assert build_suite(threat, ENV, B, victim=victim, **P.plan_bootstrap("3", ENV))["plan"].value == "critic"
    with pytest.raises(ValueError, match="unknown protocol version"):
        P.plan_bootstrap("5", ENV)


def test_ppo_log_std_leaves_a_protocol_4_cell_unchanged(tmp_path):
    """log_std changes no deterministic action, but MAS/LAS's density surrogate read it: the protocol-4 cell
    scores with σ = 1 (``unit_scale_surrogate``), so a scaled log_std gives bit for bit the same cell."""
    from robust_rl.leaderboard.submit import run_protocol_cell

    model = ZOO / "ppo-LunarLanderContinuous-v3" / "model.zip"
    edited = _edit(model, tmp_path / "log_std.zip", data={},
                   weights=lambda s: s.__setitem__("log_std", s["log_std"] - 3.0))

    def cell(path, version):
        out = tmp_path / f"{path.stem}-{version}"
        run_protocol_cell({"cell": "b", "kind": "budget", "model": str(path), "env_id": ENV, "algo": "ppo",
                           "name": "t", "obs_norm": None, "quick": True, "protocol_version": version,
                           "budget": B, "threat": "action-l2l2-h5", "episodes": 1, "seed": 0, "adversary": None,
                           "attacks": ["mas", "las"]}, str(out))
        return json.loads((out / "cells" / "b.json").read_text())["result"]["attacks"]

    assert cell(edited, "4") == cell(model, "4")
    assert cell(edited, "3") != cell(model, "3")  # protocol 3 read log_std: the same edit moved MAS/LAS
