"""Plan distillation (``train_adversary(init="plan")``): the demonstrations replay the planner's δ exactly, the
cloned policy reproduces what it was fitted to through the attack's own numpy forward and normalisation, the
run is seeded, and bad options are one-line errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from robust_rl.attacks.learned import LearnedAttack
from robust_rl.train.adversary_env import TRAIN_SEED_BASE

ENV = "Hopper-v5"
BUDGETS = (0.25, 0.5)
PLAN = {"tail": 2, "candidates": 2}  # a cheap planner: the test is about the plumbing, not its strength


@pytest.fixture(scope="module")
def victim():
    from robust_rl.agents import load_agent

    return load_agent(f"zoo:ppo-{ENV}")


def _demos(victim, **kw):
    from robust_rl.train.distill import collect_plan_demos

    return collect_plan_demos(victim, ENV, budgets=BUDGETS, budget_scale=0.5, episodes=2, seed=4,
                              plan_options=PLAN, max_steps=30, **kw)


@pytest.fixture(scope="module")
def demos(victim):
    return _demos(victim)


@pytest.fixture(scope="module")
def cloned(victim, tmp_path_factory):
    from robust_rl.train.adversary import train_adversary

    out = tmp_path_factory.mktemp("distill") / "adv"
    return train_adversary(victim, ENV, budgets=BUDGETS, timesteps=128, seed=4, out=out, n_envs=1,
                           init_candidates=3, init_episodes=1, init_max_steps=30, checkpoints=1,
                           ppo_kwargs={"n_steps": 64, "batch_size": 64, "n_epochs": 1}, select_episodes=1,
                           init="plan", distill_episodes=2, distill_max_steps=30, plan_options=PLAN)


def test_demos_are_the_planners_deltas_on_training_seeds(victim, demos):
    from robust_rl.attacks.plan import PlanAttack
    from robust_rl.envs import make_env
    from robust_rl.envs.virtual import EnvListSims
    from robust_rl.train.adversary_env import training_seeds

    X, U, stats = demos["X"], demos["U"], demos["stats"]
    assert X.shape == (2 * 2 * 30, 11 + 3 + 3) and U.shape == (120, 3)  # Hopper survives 30 steps at these budgets
    assert [b["lengths"] for b in stats["per_budget"]] == [[30, 30], [30, 30]]
    # Replayed through the windows, u = δ / B never spends more than B in any window of H = 5 steps.
    for j, budget in enumerate(BUDGETS):
        for ep in range(2):
            rows = np.arange(j * 60 + ep, (j + 1) * 60, 2)  # the batch interleaves the two episodes
            norms = np.linalg.norm(budget * U[rows], axis=-1).reshape(-1, 5)
            assert (np.linalg.norm(norms, axis=-1) <= budget * (1 + 1e-9)).all()
            left = X[rows, 14].reshape(-1, 5)  # B_rem / B at each step: a window starts full
            assert np.all(left[:, 0] == 1.0) and np.all(np.diff(left, axis=1) <= 1e-12)
    # The first step of each episode is the planner's own first δ on that training seed.
    seeds = training_seeds(4 * 1000 + 997, 4)
    assert (seeds >= TRAIN_SEED_BASE).all()
    for j, budget in enumerate(BUDGETS):
        plan = PlanAttack(budget=budget, seed=4, **PLAN)
        envs = [make_env(ENV) for _ in range(2)]
        obs = np.stack([e.reset(seed=int(s))[0] for e, s in zip(envs, seeds[2 * j:2 * j + 2])])
        plan.reset(2, envs[0].action_space)
        plan.deterministic = True
        plan.episode_start(np.arange(2))
        nominal = victim.act(obs, deterministic=True)
        delta = plan.perturb(victim, obs, nominal, rows=np.arange(2), sims=EnvListSims(envs))
        np.testing.assert_allclose(budget * U[j * 60:j * 60 + 2], delta, rtol=1e-12, atol=1e-15)
        for e in envs:
            e.close()


def test_demos_reproduce(victim, demos):
    again = _demos(victim)
    assert np.array_equal(again["X"], demos["X"]) and np.array_equal(again["U"], demos["U"])


def test_behaviour_clone_fits_a_known_map():
    import gymnasium as gym
    from stable_baselines3 import PPO

    env = gym.make("Pendulum-v1")
    model = PPO("MlpPolicy", env, seed=0, device="cpu", policy_kwargs={"net_arch": [32, 32]})
    rng = np.random.default_rng(0)
    X = rng.normal(size=(2000, 3)) * [1.0, 5.0, 0.1] + [0.0, 3.0, -1.0]
    U = np.tanh(X[:, :1] - 0.2 * (X[:, 1:2] - 3.0) + 5.0 * (X[:, 2:3] + 1.0)) * 0.8
    from robust_rl.train.distill import behaviour_clone

    bc = behaviour_clone(model, X, U, epochs=40, seed=0)
    assert bc["mse_after"]["holdout"] < 0.02 * bc["mse_before"]["holdout"]
    np.testing.assert_allclose(bc["obs_mean"], X.mean(0))
    np.testing.assert_allclose(bc["obs_var"], X.var(0))


def test_cloned_start_is_a_checkpoint_and_acts_as_fitted(victim, cloned, demos):
    card = json.loads((cloned / "card.json").read_text())
    assert card["training"]["init"] == "plan"
    d = card["training"]["distill"]
    assert d["demos"]["steps"] == 120 and d["demos"]["seed_stream"] == 4997
    bc = d["behaviour_cloning"]
    assert bc["mse_after"]["train"] < bc["mse_before"]["train"]
    paths = {c["path"] for c in card["checkpoints"]}
    assert {"checkpoints/step_0", "checkpoints/constant"} <= paths
    assert set(card["selection"]["victim_return_on_training_seeds"]) == paths
    # The training collected the same demonstrations as above (seeded: the constant search's u seeds the
    # planner in training, not above, so compare the observations of the first step only, which do not
    # depend on the planner), and the cloned start's numpy forward (LearnedAttack: its own obs_norm.npz)
    # equals the torch model's mean on the same normalised inputs.
    step0 = LearnedAttack(adversary=cloned / "checkpoints" / "step_0", budget=0.5)
    norm = np.load(cloned / "checkpoints" / "step_0" / "obs_norm.npz")
    from stable_baselines3 import PPO

    model = PPO.load(cloned / "checkpoints" / "step_0" / "adversary.zip", device="cpu")
    X = demos["X"][:8]
    xn = np.clip((X - norm["mean"]) / np.sqrt(norm["var"] + norm["epsilon"]), -norm["clip_obs"], norm["clip_obs"])
    with torch.no_grad():
        want = model.policy.get_distribution(torch.as_tensor(xn, dtype=torch.float32)).distribution.mean.numpy()
    np.testing.assert_allclose(step0.policy_mean(X.astype(np.float32)), np.clip(want, -1, 1), atol=1e-5)
    np.testing.assert_allclose(norm["mean"].shape, (17,))
    constant = LearnedAttack(adversary=cloned / "checkpoints" / "constant", budget=0.5)
    np.testing.assert_allclose(constant.policy_mean(X.astype(np.float32)),
                               np.broadcast_to(card["training"]["init_search"]["u"], (8, 3)), atol=1e-7)


def test_per_budget_start_plays_each_budgets_constant(tmp_path):
    """init="per-budget": a constant u searched per budget, cloned as a function of the budget feature; the
    cloned step 0 plays each budget's own u (to the fit's accuracy) through LearnedAttack's numpy forward."""
    from robust_rl.agents import load_agent
    from robust_rl.train.adversary import train_adversary
    from robust_rl.train.adversary_env import AdversaryEnv

    env = "LunarLanderContinuous-v3"
    lander = load_agent(f"zoo:ppo-{env}")
    out = train_adversary(lander, env, budgets=(1.0, 3.0), timesteps=64, seed=2,
                          out=tmp_path / "pb", n_envs=1, init_candidates=5, init_episodes=1, init_max_steps=40,
                          checkpoints=1, ppo_kwargs={"n_steps": 64, "batch_size": 64, "n_epochs": 1},
                          select_episodes=1, init="per-budget")
    card = json.loads((out / "card.json").read_text())
    per = card["training"]["distill"]["per_budget_search"]
    assert [r["budget"] for r in per] == [1.0, 3.0] and all(r["candidates"] == 5 + 2 for r in per)
    demos = card["training"]["distill"]["demos"]
    assert [b["u"] for b in demos["per_budget"]] == [r["u"] for r in per] and demos["seed_stream"] == 2996
    assert {"checkpoints/step_0", "checkpoints/constant"} <= {c["path"] for c in card["checkpoints"]}
    step0 = LearnedAttack(adversary=out / "checkpoints" / "step_0", budget=1.0)
    rng = np.random.default_rng(0)
    for r in per:  # observations as the env makes them: a few steps of a real episode, at this budget
        adv_env = AdversaryEnv(env, lander, budgets=(1.0, 3.0))
        x, _ = adv_env.reset(options={"episode_seed": int(TRAIN_SEED_BASE + rng.integers(1000)), "budget": r["budget"]})
        xs = [x]
        for _ in range(9):
            xs.append(adv_env.step(np.asarray(r["u"]))[0])
        adv_env.close()
        got = step0.policy_mean(np.stack(xs))
        assert np.ptp(got, axis=0).max() < 1e-6  # a function of the budget feature alone
        assert np.abs(got - np.asarray(r["u"])).max() < 0.02, (r["budget"], got, r["u"])


@pytest.mark.parametrize("kw,match", [({"init": "cem"}, "init must be one of"),
                                      ({"init": "plan", "per_step": True}, "window budgets")])
def test_bad_init_options(victim, tmp_path, kw, match):
    from robust_rl.train.adversary import train_adversary

    with pytest.raises(ValueError, match=match):
        train_adversary(victim, ENV, budgets=BUDGETS, timesteps=64, out=tmp_path / "x", **kw)
    assert not (tmp_path / "x").exists()  # nothing written


def test_cli_bad_init_exits_2(tmp_path, capsys):
    from robust_rl.cli import main

    code = main(["adversary", "train", "--victim", f"zoo:ppo-{ENV}", "--env", ENV, "--budget", "0.5",
                 "--init", "plan", "--per-step", "--out", str(tmp_path / "a"), "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "window budgets" in err[0]
