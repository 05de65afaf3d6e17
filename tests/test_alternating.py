"""Alternating (ATLA-style) training: population draws, budgets per window for every member, the ramp, the
adversary retrained against the current agent, kill-and-resume of the adversary/population state, adv/* logs."""

from __future__ import annotations

import glob
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from robust_rl.attacks import make_attack
from robust_rl.attacks.learned import LearnedAttack
from robust_rl.attacks.universal import UniversalAttack
from robust_rl.train.alternating import AlternatingCallback, atla_options
from robust_rl.train.population import RETIRED, PopulationAttack

H, B = 3, 1.0


def _space():
    import gymnasium as gym

    return gym.spaces.Box(-2.0, 2.0, (1,), np.float32)


def test_population_draw_frequencies_match_weights_and_are_seeded():
    weights = {"a": 0.5, "b": 0.3, "c": 0.2}

    def pop(seed):
        p = PopulationAttack(budget=B, horizon=H, seed=seed)
        for k, w in weights.items():
            p.set_member(k, make_attack("random", budget=B, seed=0), weight=w)
        p.reset(20_000, _space())
        return p

    p = pop(3)
    freq = np.bincount(p.assigned, minlength=3) / p.n_envs
    sigma = np.sqrt(np.array(list(weights.values())) * (1 - np.array(list(weights.values()))) / p.n_envs)
    assert np.all(np.abs(freq - list(weights.values())) < 4 * sigma), freq
    assert p.take_counts() == {k: int(n) for k, n in zip(weights, np.bincount(p.assigned))}
    np.testing.assert_array_equal(pop(3).assigned, p.assigned)  # seeded
    assert not np.array_equal(pop(4).assigned, p.assigned)
    # A replaced member's rows finish their episode on the replaced instance; a zero-weight member is never drawn.
    rows_b = np.nonzero(p.assigned == 1)[0]
    p.set_member("b", make_attack("random", budget=B, seed=1), weight=0.0)
    assert np.all(p.assigned[rows_b] == RETIRED)
    p.episode_start(np.arange(p.n_envs))
    assert not np.any(p.assigned == 1) and np.all(p.assigned >= 0) and p._retired == []
    assert p.weights() == pytest.approx({"a": 0.5 / 0.7, "b": 0.0, "c": 0.2 / 0.7})


def test_replaced_member_serves_its_running_episodes_to_the_end():
    """A refitted universal pattern replaces the old one mid-episode: rows already running keep the old
    pattern (exactly its δ's, windows intact) until their episode ends, then draw the new one."""
    from robust_rl.attacks.universal import UniversalAttack

    d, n = 1, 3
    old_u, new_u = np.array([[1.0]]), np.array([[-1.0]])
    pop = PopulationAttack(budget=B, horizon=H, seed=0)
    pop.set_member("universal", UniversalAttack(budget=B, pattern=old_u, horizon=H), weight=1.0)
    pop.reset(n, _space())
    obs, act = np.zeros((n, 4)), np.zeros((n, d))
    rows = np.arange(n)
    first = pop.perturb(None, obs, act, rows=rows)
    pop.set_member("universal", UniversalAttack(budget=B, pattern=new_u, horizon=H), weight=1.0)
    assert np.all(pop.assigned == RETIRED)
    per_step = B / np.sqrt(H)
    for _ in range(2 * H):  # the old pattern, across window boundaries, at its full per-step norm
        delta = pop.perturb(None, obs, act, rows=rows)
        np.testing.assert_array_equal(delta, first)
        np.testing.assert_allclose(delta, np.full((n, 1), per_step), rtol=1e-12)
    pop.episode_start(np.array([0]))
    delta = pop.perturb(None, obs, act, rows=rows)
    np.testing.assert_allclose(delta[0], [-per_step], rtol=1e-12)  # the new instance
    np.testing.assert_array_equal(delta[1:], first[1:])
    assert pop.assigned[0] == 0 and len([a for a in pop._retired if a is not None]) == 1
    pop.budget = 2 * B  # the ramp reaches retired instances too
    assert pop._retired[0].budget == 2 * B
    pop.episode_start(np.array([1, 2]))
    assert pop._retired == [] and np.all(pop.assigned == 0)


def _tiny_victim():
    from stable_baselines3 import PPO

    from robust_rl.train.callbacks import live_victim

    model = PPO("MlpPolicy", "Pendulum-v1", n_steps=64, seed=0, device="cpu", policy_kwargs={"net_arch": [8]})
    return live_victim(model, frozen=True)


def _learned_member(victim):
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from robust_rl.train.adversary_env import AdversaryEnv

    venv = DummyVecEnv([lambda: AdversaryEnv("Pendulum-v1", victim, budgets=(0.25 * B, B), horizon=H)])
    adv = PPO("MlpPolicy", venv, n_steps=64, seed=0, device="cpu", policy_kwargs={"net_arch": [8]})
    with torch.no_grad():
        adv.policy.action_net.bias.fill_(3.0)  # saturated u = 1: the largest proposal every step
    adv.adversary_card = {"kind": "robust_rl.learned_adversary", "env_id": "Pendulum-v1",
                          "threat": {"spatial": "l2", "temporal": "l2", "horizon": H, "per_step": False,
                                     "relative": False, "budgets": [0.25 * B, B], "budget_conditioned": True,
                                     "budget_scale": B}, "policy": {"activation": "tanh"}}
    return LearnedAttack(adversary=adv, budget=B, horizon=H, env_id="Pendulum-v1")


def test_every_member_keeps_every_window_within_the_ramping_budget():
    """Per member (one-hot weights) and for the mixture: from each episode start, every window of H steps has
    ||(||delta_t||_2)_t||_2 <= the largest budget B_t inside it (the ramp only grows B)."""
    from robust_rl.train.adversarial import AdversarialActionVecEnv
    from robust_rl.train.alternating import population_for
    from robust_rl.train.runner import build_vec_env

    victim = _tiny_victim()
    pop = population_for({"attack": "learned", "budget": B, "horizon": H,
                          "atla": {"weights": {"las": 1.0, "random": 1.0, "bias": 1.0}, "las": {"steps": 3}}},
                         seed=0)
    assert "bias" in pop.names and pop.member("bias").hold
    pop.set_member("learned", _learned_member(victim), weight=1.0)
    pop.set_member("universal", UniversalAttack(budget=B, pattern=[[1.0], [-0.5]], horizon=H), weight=1.0)
    pop.set_member("snapshot-x", make_attack("las", budget=B, horizon=H, steps=2, seed=5), weight=1.0)
    venv = AdversarialActionVecEnv(build_vec_env("Pendulum-v1", n_envs=2, seed=0, exact=True), pop, seed=0)
    venv.victim = victim
    names = list(pop.names)
    for focus in [*names, None]:
        for k in names:
            pop.set_weight(k, 1.0 if focus in (k, None) else 0.0)
        venv.set_budget_scale(0.25)  # windows open at the budget of their start; the ramp never lowers B
        obs = venv.reset()
        used, norms, budgets = set(), [], []
        for t in range(30):
            venv.set_budget_scale(0.25 + 0.75 * t / 29)  # the ramp: B grows every step
            used.update(pop.names[i] for i in pop.assigned)
            act = victim.act(obs, deterministic=True)
            obs, _r, _d, infos = venv.step(act)
            norms.append([i["adv"]["delta_l2"] for i in infos])
            budgets.append(infos[0]["adv"]["budget"])
        if focus is not None:
            assert used == {focus}
        norms, budgets = np.array(norms), np.array(budgets)
        assert norms.max() > 0.05
        for s in range(0, 30, H):
            win = np.sqrt((norms[s:s + H] ** 2).sum(0))
            assert np.all(win <= budgets[s:s + H].max() * (1 + 1e-9)), (focus, s, win)
    venv.close()


def test_ramp_schedule_is_exactly_as_configured():
    cb = AlternatingCallback({"attack": "learned", "budget": 2.0, "prob": 0.8,
                              "atla": {"ramp_frac": 0.4, "prob_start": 0.2, "budget_start": 0.3}}, env_id="Pendulum-v1")
    cb.model = type("M", (), {"_total_timesteps": 1000})()
    for t in (0, 100, 250, 399, 400, 401, 1000):
        r = min(1.0, t / 400)
        assert cb.prob_at(t) == pytest.approx(0.2 + 0.6 * r, abs=1e-15)
        assert cb.budget_scale(t) == pytest.approx(0.3 + 0.7 * r, abs=1e-15)
    assert cb.adv_budgets == pytest.approx((0.6, 1.3, 2.0))
    for bad in ({"ramp_frac": 0}, {"ramp_frac": 1.5}, {"weights": {"plan": 1}}, {"agent_rollouts": 0}, {"nope": 1},
                {"bias": {"radius": "big"}}, {"bias": {"scale": 2}}):
        with pytest.raises(ValueError, match="atla"):
            atla_options({"atla": bad})


RECIPE = {"Pendulum-v1": {
    "policy": "MlpPolicy", "n_timesteps": 512, "n_envs": 2, "n_steps": 64, "batch_size": 64, "n_epochs": 1,
    "normalize": True, "eval_freq": 100000, "checkpoint_freq": 128, "policy_kwargs": {"net_arch": [8]},
    "adversary": {"eval_freq": 100000, "eval_episodes": 1, "prob": 0.8, "atla": {
        "agent_rollouts": 2, "adversary_iterations": 1, "adversary_n_steps": 64, "init_candidates": 2,
        "ramp_frac": 0.5, "universal": {"population": 2, "iterations": 1, "fit_episodes": 1, "fit_max_steps": 30}}}}}


def _state(module):
    return {k: v.detach().clone() for k, v in module.state_dict().items()}


def test_alternation_retrains_the_adversary_against_the_current_agent_logs_and_resumes(tmp_path, monkeypatch):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from robust_rl.cli import main

    phases = []
    original = AlternatingCallback.run_phase

    def spy(self):
        agent = _state(self.model.policy)
        adv_before = _state(self.adv_model.policy)
        original(self)
        phases.append({"t": self.num_timesteps, "agent": agent, "victim": _state(self.phase_victim.policy),
                       "before": adv_before, "after": _state(self.adv_model.policy),
                       "learned_is_live": self.pop.member("learned").policy_mean(
                           np.zeros((1, self.pop.member("learned").in_dim)))})

    monkeypatch.setattr(AlternatingCallback, "run_phase", spy)
    (tmp_path / "ppo.yaml").write_text(yaml.safe_dump(RECIPE))
    args = ["train", str(tmp_path / "ppo.yaml"), "--env", "Pendulum-v1", "--adversary", "learned", "--adv-budget",
            "1", "--adv-horizon", "3", "--out", str(tmp_path / "runs"), "--no-progress"]
    assert main([*args, "--tensorboard", str(tmp_path / "tb")]) == 0
    run = tmp_path / "runs" / "ppo-Pendulum-v1-s0"
    # Phases at training start and every 2 rollouts of 128 steps.
    assert [p["t"] for p in phases] == [0, 256, 512]
    for p in phases:
        for k in p["agent"]:  # the adversary's victim is the agent as it was at the phase start ...
            assert torch.equal(p["agent"][k], p["victim"][k]), k
        assert any(not torch.equal(p["before"][k], p["after"][k]) for k in p["after"])  # ... and it trained
    assert any(not torch.equal(phases[0]["agent"][k], phases[1]["agent"][k]) for k in phases[0]["agent"])
    # TensorBoard adv/*: ramp values exactly at the logged steps, phases, adversary steps, population keys.
    (tb,) = glob.glob(str(tmp_path / "tb" / "*"))
    ea = EventAccumulator(tb)
    ea.Reload()
    tags = set(ea.Tags()["scalars"])
    assert {"adv/phase", "adv/adversary_timesteps", "adv/adversary_episodes", "adv/pop/learned_weight",
            "adv/pop/universal_frac", "adv/pop/las_frac", "adv/pop/random_frac"} <= tags, tags
    f32 = np.float32
    for e in ea.Scalars("adv/attack_prob"):
        assert f32(e.value) == f32(0.1 + 0.7 * min(1.0, e.step / 256))
    for e in ea.Scalars("adv/budget"):
        assert f32(e.value) == f32(1.0 * (0.25 + 0.75 * min(1.0, e.step / 256)))
    assert [(e.step, e.value) for e in ea.Scalars("adv/phase")] == [(128, 0), (256, 1), (512, 2)]
    assert [e.value for e in ea.Scalars("adv/adversary_timesteps")] == [128, 256, 384]
    fracs = [e for k in tags if k.startswith("adv/pop/") and k.endswith("_frac") for e in ea.Scalars(k)]
    by_step = {}
    for e in fracs:
        by_step[e.step] = by_step.get(e.step, 0.0) + e.value
    assert all(v == pytest.approx(1.0, abs=1e-6) or v == 0 for v in by_step.values())

    # Kill-and-resume: drop the last checkpoint and the final files; the run resumes at step 384 and must
    # restore phase 1 (agent step 256): its adversary, its universal pattern and snapshot phase-0000.
    ckpts = sorted((run / "checkpoints").glob("step-*"))
    assert [c.name for c in ckpts] == ["step-0000000384", "step-0000000512"]
    shutil.rmtree(ckpts[-1])
    (run / "done.json").unlink()
    shutil.rmtree(run / "atla" / "phase-0002")
    restored = {}
    orig_restore = AlternatingCallback._restore

    def spy_restore(self, phase_dir):
        orig_restore(self, phase_dir)
        restored.update(dir=phase_dir.name, adv=_state(self.adv_model.policy), t=self.num_timesteps,
                        snapshots=sorted(k for k in self.pop.names if self.pop.weights()[k] > 0 and "snap" in k),
                        unit=self.pop.member("universal").unit.copy(), phase=self.phase)

    monkeypatch.setattr(AlternatingCallback, "_restore", spy_restore)
    phases.clear()
    assert main(args) == 0
    assert restored["dir"] == "phase-0001" and restored["t"] == 384 and restored["phase"] == 1
    for k, v in phases_saved_state(run / "atla" / "phase-0001").items():
        assert torch.equal(restored["adv"][k], v), k
    with np.load(run / "atla" / "phase-0001" / "universal.npz") as z:
        np.testing.assert_array_equal(restored["unit"], z["pattern"])
    assert restored["snapshots"] == ["snapshot-phase-0000"]
    assert [p["t"] for p in phases] == [512]  # the resumed run alternates on the same schedule
    assert json.loads((run / "atla" / "phase-0002" / "state.json").read_text())["phase"] == 2


def phases_saved_state(phase_dir: Path):
    from stable_baselines3 import PPO

    return _state(PPO.load(phase_dir / "adversary_full.zip", device="cpu").policy)
