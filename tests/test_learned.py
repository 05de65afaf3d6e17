"""Learned δ-adversary: AdversaryEnv, train_adversary, LearnedAttack (budget per window, shared observation,
card checks, CLI errors, seeded reproduction, alternation with an in-memory model)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from robust_rl.attacks import make_attack
from robust_rl.attacks.learned import LearnedAttack, adversary_observation
from robust_rl.train.adversary_env import TRAIN_SEED_BASE, AdversaryEnv, _GivenU, training_seeds

ENV = "LunarLanderContinuous-v3"


@pytest.fixture(scope="module")
def victim():
    from robust_rl.agents import load_agent

    return load_agent(f"zoo:ppo-{ENV}")


@pytest.fixture(scope="module")
def trained(victim, tmp_path_factory):
    """A tiny budget-conditioned adversary (two budgets), trained for 256 steps."""
    from robust_rl.train.adversary import train_adversary

    out = tmp_path_factory.mktemp("adv") / "adv"
    return train_adversary(victim, ENV, budgets=(1.0, 2.0), timesteps=256, seed=3, out=out, n_envs=2,
                           init_candidates=3, init_episodes=1, init_max_steps=60, checkpoints=2,
                           ppo_kwargs={"n_steps": 64, "batch_size": 64, "n_epochs": 1}, victim_name="zoo:test",
                           select_episodes=1, init="constant")


def _window_norms(deltas: np.ndarray, horizon: int, ps: float, pt: float) -> np.ndarray:
    """ℓ_{p_t} norm of the per-step ℓ_{p_s} norms over each window of ``horizon`` steps from the start."""
    u = np.linalg.norm(deltas, ord=ps, axis=-1)
    pad = (-len(u)) % horizon
    u = np.concatenate([u, np.zeros(pad)]).reshape(-1, horizon)
    return np.linalg.norm(u, ord=pt, axis=-1)


@pytest.mark.parametrize("spatial,temporal", [("l1", "l1"), ("l1", "l2"), ("l2", "l1"), ("l2", "l2")])
def test_adversary_env_never_exceeds_window_budget(victim, spatial, temporal):
    ps, pt = {"l1": 1.0, "l2": 2.0}[spatial], {"l1": 1.0, "l2": 2.0}[temporal]
    env = AdversaryEnv(ENV, victim, budgets=(0.5, 2.0), horizon=5, spatial=spatial, temporal=temporal, seed=1)
    rng = np.random.default_rng(0)
    for budget in (0.5, 2.0):
        env.reset(options={"budget": budget, "episode_seed": TRAIN_SEED_BASE + 7})
        deltas = []
        for _ in range(120):  # saturating and small u, so windows both run dry and stay partly unspent
            u = rng.uniform(-1, 1, 2) * rng.choice([0.1, 1.0, 5.0])
            _obs, reward, term, trunc, info = env.step(u)
            assert reward == -info["victim_reward"]
            deltas.append(info["delta"])
            if term or trunc:
                break
        norms = _window_norms(np.array(deltas), 5, ps, pt)
        assert norms.max() <= budget * (1 + 1e-9)
        assert norms.max() >= 0.99 * budget  # the budget is reachable: the map is not needlessly timid
    env.close()


def test_constant_u_is_the_constant_delta_that_fits_every_window():
    """u with ‖u‖_2 = H^{-1/2} gives δ_t = B·u at every step of every window (ℓ2/ℓ2): never cut by the cap."""
    class Box:
        low, high = -np.ones(3), np.ones(3)

    att = _GivenU(budget=0.8, horizon=5, spatial_p=2, temporal_p=2)
    att.reset(2, Box)
    u = np.array([0.3, -0.2, 0.1])
    u = u / np.linalg.norm(u) / np.sqrt(5)
    att.set_u(u)
    for _ in range(12):
        att.observe(np.zeros((2, 4)), np.zeros((2, 3)), np.arange(2))
        delta = att.perturb(None, np.zeros((2, 4)), np.zeros((2, 3)))
        np.testing.assert_allclose(delta, np.broadcast_to(0.8 * u, (2, 3)), rtol=1e-12)
    # and a window's steps-left / budget-left features follow the accounting in closed form
    x = att.observe(np.zeros((2, 4)), np.zeros((2, 3)), np.arange(2))  # step 12: third step of window 3
    np.testing.assert_allclose(x[:, -2], np.sqrt(1 - 2 / 5), rtol=1e-6)
    np.testing.assert_allclose(x[:, -1], 3 / 5, rtol=1e-6)


def test_training_and_evaluation_seeds_are_disjoint():
    from robust_rl.eval.evaluate import episode_seeds

    train = training_seeds(0, 1000)
    assert train.min() >= 2**31 and train.max() < 2**32
    assert max(episode_seeds(s, 200) for s in range(5))[0] < 2**31 - 1


def test_card_and_checkpoints(trained):
    card = json.loads((trained / "card.json").read_text())
    assert card["env_id"] == ENV and card["threat"]["budgets"] == [1.0, 2.0]
    assert card["threat"]["budget_conditioned"] and card["threat"]["budget_scale"] == 2.0
    assert len(card["victim"]["sha256"]) == 64
    assert card["training"]["wall_s"] > 0 and card["training"]["cpu_s"] > 0
    assert "rollout/ep_rew_mean" in card["tensorboard"]["keys"]
    assert card["training"]["init_search"]["candidates"] == 2 * 2 + 1  # ± each axis, then one refinement
    assert (trained / "adversary.zip").is_file() and (trained / "obs_norm.npz").is_file()
    ck = trained / card["checkpoints"][0]["path"]
    att = LearnedAttack(adversary=ck, budget=1.5, env_id=ENV)  # a checkpoint is an adversary too
    assert att.in_dim == card["observation"]["dim"] == 8 + 2 + 3


def test_selection_keeps_the_best_checkpoint(trained):
    card = json.loads((trained / "card.json").read_text())
    sel = card["selection"]
    scores = sel["victim_return_on_training_seeds"]
    assert set(scores) == {c["path"] for c in card["checkpoints"]} >= {"checkpoints/step_0", "checkpoints/step_256"}
    assert sel["chosen"] == min(scores, key=scores.get)
    assert (trained / "adversary.zip").read_bytes() == (trained / sel["chosen"] / "adversary.zip").read_bytes()
    step0 = LearnedAttack(adversary=trained / "checkpoints" / "step_0", budget=1.0)
    x = np.random.default_rng(1).normal(size=(4, step0.in_dim)).astype(np.float32)
    u0 = card["training"]["init_search"]["u"]
    np.testing.assert_allclose(step0.policy_mean(x), np.broadcast_to(u0, (4, 2)), atol=1e-7)  # the constant δ


def test_seeded_training_reproduces(victim, trained, tmp_path):
    from robust_rl.train.adversary import train_adversary

    again = train_adversary(victim, ENV, budgets=(1.0, 2.0), timesteps=256, seed=3, out=tmp_path / "b", n_envs=2,
                            init_candidates=3, init_episodes=1, init_max_steps=60, checkpoints=2,
                            ppo_kwargs={"n_steps": 64, "batch_size": 64, "n_epochs": 1}, victim_name="zoo:test",
                            select_episodes=1, init="constant")
    a, b = (LearnedAttack(adversary=p, budget=1.0) for p in (trained, again))
    for (wa, ba), (wb, bb) in zip(a._layers, b._layers):
        assert np.array_equal(wa, wb) and np.array_equal(ba, bb)
    ca, cb = (json.loads((p / "card.json").read_text()) for p in (trained, again))
    assert ca["curve"] == [{**r, "wall_s": ra["wall_s"]} for r, ra in zip(cb["curve"], ca["curve"])]


def test_attack_replays_the_training_env_bit_for_bit(victim, trained):
    """The attack and AdversaryEnv build the same observation and δ: evaluate() under LearnedAttack and a
    manual AdversaryEnv rollout driven by the same policy agree on every δ and on the return."""
    from robust_rl.eval import evaluate

    res = evaluate(victim, ENV, make_attack("learned", budget=1.5, horizon=5, adversary=trained, env_id=ENV),
                   episodes=2, seed=0, max_steps=80, trace=True)
    policy = LearnedAttack(adversary=trained, budget=1.5)
    env = AdversaryEnv(ENV, victim, budgets=(1.0, 2.0), horizon=5)
    for rec in res.records:
        x, _ = env.reset(options={"episode_seed": rec["seed"], "budget": 1.5})
        ret, deltas = 0.0, []
        for _ in range(rec["length"]):
            x, r, term, trunc, info = env.step(np.clip(policy.policy_mean(x[None])[0], -1, 1))
            ret -= r
            deltas.append(info["delta"])
        traced = [t["delta"] for t in res.traces if t["episode"] == rec["episode"]]
        np.testing.assert_allclose(np.array(deltas), np.array(traced), rtol=0, atol=1e-12)
        assert ret == pytest.approx(rec["return"], abs=1e-9)
        assert rec["max_window_norm"] <= 1.5 * (1 + 1e-9)


def test_numpy_actor_matches_sb3(trained):
    from stable_baselines3 import PPO

    att = LearnedAttack(adversary=trained, budget=1.0)
    model = PPO.load(trained / "adversary.zip", device="cpu")
    x = np.random.default_rng(0).normal(size=(16, att.in_dim)).astype(np.float32)
    z = att.normalize(x).astype(np.float32)
    with torch.no_grad():
        mean = model.policy.get_distribution(torch.as_tensor(z)).distribution.mean.numpy()
    np.testing.assert_allclose(att.policy_mean(x), mean, atol=1e-5)


@pytest.mark.parametrize("bad,match", [({"env_id": "Hopper-v5"}, "trained on"), ({"spatial_p": "l1"}, "spatial"),
                                       ({"temporal_p": "l1"}, "temporal"), ({"horizon": 4}, "horizon"),
                                       ({"budget": 2.5}, "outside"), ({"per_step": True}, "horizon|per_step")])
def test_card_mismatch_raises(trained, bad, match):
    kw = {"adversary": trained, "budget": 1.0, "horizon": 5, "env_id": ENV, **bad}
    with pytest.raises(ValueError, match=match):
        LearnedAttack(**kw)


def test_cli_bad_options_exit_2(trained, capsys):
    from robust_rl.cli import main

    base = ["attack", "--agent", "zoo:ppo-Hopper-v5", "--env", "Hopper-v5", "--attack", "learned", "--budget", "1"]
    assert main(base) == 2
    assert main([*base, "--adversary", str(trained)]) == 2
    assert main([*base[:4], ENV, *base[5:], "--adversary", str(trained), "--spatial", "l1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and "--adversary" in err[0] and "Hopper-v5" in err[1] and "spatial" in err[2]


def _wild_model(victim, per_step=False):
    """An in-memory PPO adversary with large outputs (budget stress) — no card, no normalisation."""
    from stable_baselines3 import PPO

    env = AdversaryEnv(ENV, victim, budgets=(1.0,), horizon=5, spatial="l1", temporal="l2", per_step=per_step)
    model = PPO("MlpPolicy", env, n_steps=64, seed=0, device="cpu", policy_kwargs={"net_arch": [16]})
    with torch.no_grad():
        model.policy.action_net.weight.mul_(300.0)
    return model


@pytest.mark.parametrize("spatial", ["l1", "l2"])
def test_learned_attack_budget_per_window_in_evaluate(victim, spatial):
    from robust_rl.eval import evaluate

    att = LearnedAttack(adversary=_wild_model(victim), budget=1.0, horizon=5, spatial_p=spatial, temporal_p="l2")
    res = evaluate(victim, ENV, att, episodes=3, seed=0, max_steps=60, trace=True)
    ps = {"l1": 1.0, "l2": 2.0}[spatial]
    for rec in res.records:
        d = np.array([t["delta"] for t in res.traces if t["episode"] == rec["episode"]])
        norms = _window_norms(d, 5, ps, 2.0)
        assert norms.max() <= 1.0 + 1e-9 and rec["max_window_norm"] <= 1.0 + 1e-9
        assert norms.max() > 0.9


def test_per_step_cap(victim):
    from robust_rl.eval import evaluate

    att = LearnedAttack(adversary=_wild_model(victim, per_step=True), budget=0.3, per_step=True)
    res = evaluate(victim, ENV, att, episodes=2, seed=0, max_steps=40, trace=True)
    norms = np.linalg.norm([t["delta"] for t in res.traces], axis=-1)
    assert norms.max() <= 0.3 * (1 + 1e-12) and norms.max() > 0.29


def test_in_memory_model_for_alternation(victim):
    """build_attack from a config dict with a live SB3 model: in-place weight updates are seen at once."""
    from robust_rl.train import build_attack

    model = _wild_model(victim)
    att = build_attack({"attack": "learned", "budget": 1.0, "horizon": 5, "spatial": "l1", "adversary": model})
    assert isinstance(att, LearnedAttack) and att.horizon == 5
    x = np.ones((1, att.in_dim), dtype=np.float32)
    before = att.policy_mean(x).copy()
    with torch.no_grad():
        model.policy.action_net.bias.add_(0.5)
    np.testing.assert_allclose(att.policy_mean(x), before + 0.5, rtol=1e-6)


def test_observation_layout():
    x = adversary_observation(np.arange(6.0).reshape(2, 3), np.ones((2, 2)), np.array([0.5, 1.0]), 0.375, 0.25)
    np.testing.assert_array_equal(x, [[0, 1, 2, 1, 1, 0.5, 0.375, 0.25], [3, 4, 5, 1, 1, 1.0, 0.375, 0.25]])
    assert x.dtype == np.float32


def test_adversary_train_cli_bad_options_exit_2(tmp_path, capsys):
    from robust_rl.cli import main

    base = ["adversary", "train", "--victim", f"zoo:ppo-{ENV}", "--env", ENV, "--out", str(tmp_path / "a")]
    assert main([*base, "--budget", "-1"]) == 2
    assert main([*base, "--budget", "1", "--spatial", "l3"]) == 2
    assert main([*base, "--budget", "1", "--temporal", "linf"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and "--budget" in err[0] and "--spatial" in err[1] and "--temporal" in err[2]
    assert not (tmp_path / "a").exists()


def test_critic_warmup_freezes_the_actor_for_its_updates(victim, tmp_path):
    """critic_warmup=k: the first k PPO updates leave the actor (and its σ) at the start; later ones move it."""
    from stable_baselines3 import PPO

    from robust_rl.train.adversary import train_adversary

    kw = dict(budgets=(1.0, 2.0), timesteps=128, seed=3, n_envs=1, init_candidates=3, init_episodes=1,
              init_max_steps=30, checkpoints=1, ppo_kwargs={"n_steps": 64, "batch_size": 64, "n_epochs": 2},
              select_episodes=0, init="constant")
    frozen = train_adversary(victim, ENV, out=tmp_path / "frozen", critic_warmup=2, **kw)  # both updates
    moved = train_adversary(victim, ENV, out=tmp_path / "moved", critic_warmup=1, **kw)  # the second moves
    u0 = json.loads((frozen / "card.json").read_text())["training"]["init_search"]["u"]
    assert json.loads((frozen / "card.json").read_text())["training"]["critic_warmup"] == 2
    a, b = (PPO.load(p / "adversary.zip", device="cpu").policy for p in (frozen, moved))
    assert torch.count_nonzero(a.action_net.weight) == 0
    np.testing.assert_array_equal(a.action_net.bias.detach().numpy(), np.float32(u0))
    np.testing.assert_array_equal(a.log_std.detach().numpy(), np.float32(-1.9))
    assert torch.count_nonzero(b.action_net.weight) > 0  # after the warm-up the actor learns


def test_per_budget_selection_routes_each_grid_budget(victim, trained, tmp_path):
    """select_per_budget: the best checkpoint per budget on that budget's training episodes; LearnedAttack at
    a grid budget plays it (its weights), elsewhere the pooled choice; a card pointing outside is refused."""
    import shutil

    from robust_rl.train.adversary import add_selection

    out = tmp_path / "adv"
    shutil.copytree(trained, out)
    card = add_selection(out, victim, episodes=1, seed=3, per_budget=True)
    sel = card["selection"]
    assert set(sel["per_budget"]) == {"1", "2"}
    for choice in sel["per_budget"].values():
        scores = choice["victim_return_on_training_seeds"]
        assert set(scores) == {c["path"] for c in card["checkpoints"]}
        assert choice["chosen"] == min(scores, key=scores.get)
    # force a per-budget choice that differs from the pooled one, and check what is loaded
    other = next(c["path"] for c in card["checkpoints"] if c["path"] != sel["chosen"])
    sel["per_budget"]["2"]["chosen"] = other
    (out / "card.json").write_text(json.dumps(card))
    routed = LearnedAttack(adversary=out, budget=2.0)
    direct = LearnedAttack(adversary=out / other, budget=2.0)
    assert routed.checkpoint == other and routed.config()["checkpoint"] == other
    for (wa, ba), (wb, bb) in zip(routed._layers, direct._layers):
        assert np.array_equal(wa, wb) and np.array_equal(ba, bb)
    between = LearnedAttack(adversary=out, budget=1.5)  # not a grid budget: the folder's own adversary
    assert between.checkpoint is None and "checkpoint" not in between.config()
    sel["per_budget"]["2"]["chosen"] = "../../elsewhere"
    (out / "card.json").write_text(json.dumps(card))
    with pytest.raises(ValueError, match="outside the adversary folder"):
        LearnedAttack(adversary=out, budget=2.0)
