"""Threat kinds (pr-mdp, nr-mdp, faults, coupled) in sweep grids and in recipes' adversary blocks, with known
answers: one sweep cell per α and α = 0 equal to the clean cell; the in-loop PR-MDP takes over exactly on the
steps its per-row generator draws (and at frequency α within a binomial CI); the in-loop NR-MDP executes
(1 − α)a + αā exactly; the in-loop VecEnv and the gymnasium ThreatWrapper execute the same actions; bad kind
options are one-line errors naming the value."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
import yaml
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecEnvWrapper

from robust_rl.attacks.takeover import FixedAdversary, NRMDPAttack, PRMDPAttack, mix
from robust_rl.attacks.threat import load_threat
from robust_rl.attacks.wrapper import ThreatWrapper
from robust_rl.eval.grid import GridError, count_cells, expand, load_grid
from robust_rl.eval.sweep import sweep
from robust_rl.train.adversarial import UnfittedAttack, build_attack
from robust_rl.train.recipes import RecipeError, resolve_recipe
from robust_rl.train.runner import build_vec_env
from robust_rl.train.wiring import adversary_callbacks, wrap_adversary

LANDER = "LunarLanderContinuous-v3"


class Recorder(VecEnvWrapper):
    """Records the actions the envs receive (below the in-loop adversary)."""

    def __init__(self, venv):
        super().__init__(venv)
        self.received: list[np.ndarray] = []

    def step_async(self, actions):
        self.received.append(np.array(actions, copy=True))
        self.venv.step_async(actions)

    def reset(self):
        return self.venv.reset()

    def step_wait(self):
        return self.venv.step_wait()


def _recipe(tmp_path, env_id, adversary, **entry):
    path = tmp_path / "recipe.yaml"
    path.write_text(yaml.safe_dump({"default": {"algo": "ppo", "policy": "MlpPolicy"},
                                    env_id: {"n_envs": 2, **entry, "adversary": adversary}}))
    return path


def _in_loop(tmp_path, adversary, *, env_id=LANDER, n_envs=2, seed=7):
    cfg = resolve_recipe(_recipe(tmp_path, env_id, adversary), env_id)["adversary"]
    rec = Recorder(build_vec_env(env_id, n_envs=n_envs, seed=0, exact=True))
    venv = wrap_adversary(rec, cfg, seed=seed)
    venv.victim = object()  # the uniform ā needs no victim; the callback attaches the learner in training
    return cfg, rec, venv


def _drive(venv, agent, steps):
    venv.reset()
    infos = []
    for _ in range(steps):
        venv.step_async(np.tile(agent, (venv.num_envs, 1)))
        infos.append([i["adv"] for i in venv.step_wait()[3]])
    return infos


# -- sweeps ------------------------------------------------------------------------------------------------------

def _grid(tmp_path, agent, **over):
    raw = {"name": "kinds", "agents": [{"agent": str(agent), "env": LANDER, "name": "tiny"}], "threat": "pr-mdp",
           "episodes": 3, "seed": 0, "max_steps": 40}
    raw.update(over)
    path = tmp_path / "grid.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


def test_prmdp_sweep_one_cell_per_alpha_and_alpha0_is_the_clean_return(tiny_models, tmp_path):
    agent = tiny_models("ppo", LANDER)
    grid = load_grid(_grid(tmp_path, agent))  # the threat file's own grid
    file_grid = load_threat("pr-mdp").budgets_for(LANDER)
    cells = expand(grid)
    assert count_cells(grid) == len(cells) == 1 + 2 * len(file_grid)  # none + (random, universal) x α
    assert sorted(c["budget"] for c in cells if c["attack"] == "random") == list(file_grid)

    path = _grid(tmp_path, agent, attacks=["none", "random"], budgets=[0.0, 0.5, 1.0])
    out = sweep(path, tmp_path / "out", progress=False)
    df = pd.read_csv(out / "results.csv", keep_default_na=False)
    rnd = df[df["attack"] == "random"]
    assert sorted(rnd["budget"].unique()) == [0.0, 0.5, 1.0] and len(rnd) == 3 * 3
    assert set(rnd["kind"]) == {"pr-mdp"} and set(rnd["threat"]) == {"pr-mdp"}
    clean = df[df["attack"] == "none"].sort_values("seed")["return"].to_numpy()
    zero = rnd[rnd["budget"] == 0.0].sort_values("seed")["return"].to_numpy()
    assert len(clean) == 3 and np.array_equal(zero, clean)  # α = 0: the clean episodes, bit for bit
    full = rnd[rnd["budget"] == 1.0].sort_values("seed")["return"].to_numpy()
    assert not np.array_equal(full, clean)  # α = 1: every action is the adversary's
    n_cells = len(list((out / "cells").glob("*.json")))
    sweep(path, tmp_path / "out", progress=False)  # a rerun resumes: nothing recomputed, nothing added
    assert len(list((out / "cells").glob("*.json"))) == n_cells == 4


def test_faults_grid_sweeps_the_listed_faults_over_their_own_grids(tiny_models, tmp_path):
    agent = tiny_models("ppo", LANDER)
    own = load_threat("faults").budgets[LANDER]
    every = expand(load_grid(_grid(tmp_path, agent, threat="faults", attacks=["none", "random"])))
    assert len(every) == 1 + sum(len(g) for g in own.values())  # default: every fault of the file
    cells = expand(load_grid(_grid(tmp_path, agent, threat="faults", attacks=["random"], faults=["drop", "delay"])))
    assert sorted((c["fault"], c["budget"]) for c in cells) == sorted(
        [("drop", float(v)) for v in own["drop"]] + [("delay", float(v)) for v in own["delay"]])
    coupled = expand(load_grid(_grid(tmp_path, agent, threat="coupled", attacks=["random"])))
    assert [c["budget"] for c in coupled] == list(load_threat("coupled").budgets_for(LANDER))


@pytest.mark.parametrize("over,match", [
    ({"budgets": [0.1, 1.5]}, r"bad value 1\.5; use numbers in \[0, 1\]"),
    ({"budgets": [-0.1]}, r"bad value -0\.1"),
    ({"threat": "faults", "faults": ["jam"]}, r"unknown fault 'jam'; use stuck, drop, delay, gain"),
    ({"threat": "faults", "faults": ["stuck"], "budgets": [0.5]}, r"stuck.*bad value 0\.5; use integers"),
    ({"faults": ["drop"]}, r"'faults' applies to a faults threat only"),
    ({"attacks": ["none", "las"]}, r"'las' does not apply to pr-mdp"),
    ({"attacks": ["learned"]}, r"'learned' needs an adversary"),
    ({"horizons": [5]}, r"do not apply to 'threat: pr-mdp'"),
    ({"attack_options": {"steps": 3}}, r"do not apply to 'threat: pr-mdp'"),
])
def test_bad_kind_grids_are_one_line_errors_naming_the_value(tiny_models, tmp_path, over, match):
    with pytest.raises(GridError, match=match) as err:
        load_grid(_grid(tmp_path, tiny_models("ppo", LANDER), **over))
    assert "\n" not in str(err.value)


def test_kind_grid_on_an_env_the_file_lacks(tiny_models, tmp_path):
    agent = tiny_models("ppo", "Pendulum-v1")
    entry = {"agent": str(agent), "env": "Pendulum-v1", "name": "p"}
    with pytest.raises(GridError, match="no budget grid for 'Pendulum-v1'.*give 'budgets:'"):
        load_grid(_grid(tmp_path, agent, agents=[entry]))
    cells = expand(load_grid(_grid(tmp_path, agent, agents=[entry], attacks=["random"], budgets=[0.2])))
    assert [c["budget"] for c in cells] == [0.2]
    with pytest.raises(GridError, match="no budget grid"):  # coupled needs the file's step bound b per env
        load_grid(_grid(tmp_path, agent, agents=[entry], threat="coupled", budgets=[0.2]))


# -- recipes: the in-loop attack ---------------------------------------------------------------------------------

def test_prmdp_recipe_takes_over_exactly_on_the_drawn_steps(tmp_path):
    alpha, seed, steps = 0.3, 7, 400
    cfg, rec, venv = _in_loop(tmp_path, {"threat": "pr-mdp", "attack": "random", "budget": alpha}, seed=seed)
    assert cfg["kind"] == "pr-mdp" and isinstance(venv.attack, PRMDPAttack) and venv.attack.alpha == alpha
    agent = np.array([0.1, -0.2])
    infos = _drive(venv, agent, steps)
    received = np.stack(rec.received)  # (steps, n_envs, 2)
    low, high = venv.low, venv.high
    took_total = 0
    for row in range(venv.num_envs):  # the known answer: row r's own stream SeedSequence([seed, r])
        g = np.random.default_rng(np.random.SeedSequence([seed, row]))
        for t in range(steps):
            take = g.random() < alpha  # the coin first, then ā, every step
            abar = g.uniform(low, high)
            want = (abar if take else agent).astype(np.float32)
            assert np.array_equal(received[t, row], want), (row, t)
            assert infos[t][row]["took"] == take
            took_total += take
    n = steps * venv.num_envs
    assert abs(took_total - alpha * n) <= 3.29 * np.sqrt(n * alpha * (1 - alpha))  # 99.9% binomial interval


def test_nrmdp_recipe_executes_the_mix_exactly(tmp_path):
    alpha, seed, steps = 0.25, 3, 200
    cfg, rec, venv = _in_loop(tmp_path, {"threat": "nr-mdp", "attack": "random", "budget": alpha}, seed=seed)
    assert isinstance(venv.attack, NRMDPAttack)
    agent = np.array([0.7, -0.4])
    _drive(venv, agent, steps)
    received = np.stack(rec.received)
    for row in range(venv.num_envs):
        g = np.random.default_rng(np.random.SeedSequence([seed, row]))
        abar = np.stack([g.uniform(venv.low, venv.high) for _ in range(steps)])
        want = mix(np.tile(agent, (steps, 1)), abar, alpha).astype(np.float32)  # (1 − α)a + αā
        assert np.array_equal(received[:, row], want)
        assert not np.array_equal(received[:, row], np.tile(agent, (steps, 1)).astype(np.float32))


def test_in_loop_vecenv_and_threat_wrapper_execute_the_same_actions(tmp_path):
    cfg, rec, venv = _in_loop(tmp_path, {"threat": "pr-mdp", "attack": "random", "budget": 0.4}, env_id="Pendulum-v1",
                              n_envs=3, seed=5)
    rng = np.random.default_rng(0)
    agent = rng.uniform(-2.5, 2.5, size=(60, 3, 1))  # some outside the box: both clip the same way
    venv.reset()
    for t in range(60):
        venv.step_async(agent[t])
        venv.step_wait()
    received = np.stack(rec.received)
    for row in range(3):
        env = ThreatWrapper(gym.make("Pendulum-v1"), build_attack(cfg, seed=5), row=row)
        env.reset(seed=0)
        got = np.stack([env.step(agent[t, row])[4]["threat"]["executed"] for t in range(60)])
        assert np.array_equal(got, received[:, row]), row


@pytest.mark.parametrize("adversary,match", [
    ({"threat": "pr-mdp", "attack": "random", "budget": 1.5}, r"adversary\.budget \(pr-mdp α\): bad value 1\.5; "
                                                              r"use numbers in \[0, 1\]"),
    ({"threat": "nr-mdp", "attack": "random", "budget": -0.2}, r"bad value -0\.2"),
    ({"threat": "pr-mdp", "attack": "random"}, r"needs 'budget:'"),
    ({"threat": "faults", "attack": "random", "fault": "jam", "budget": 1}, r"fault: bad value 'jam'"),
    ({"threat": "faults", "attack": "random", "fault": "drop", "budget": 0.5}, r"of drop\): bad value 0\.5"),
    ({"threat": "faults", "attack": "random", "fault": "drop", "budget": 1, "curriculum_steps": 10},
     r"severity does not scale"),
    ({"threat": "pr-mdp", "attack": "mas", "budget": 0.1}, r"'mas' does not apply to pr-mdp"),
    ({"threat": "pr-mdp", "attack": "learned", "budget": 0.1}, r"learned under pr-mdp"),
    ({"threat": "coupled", "attack": "learned", "budget": 0.1}, r"give 'adversary: <folder>'"),
    ({"threat": "pr-mdp", "attack": "plan", "budget": 0.1}, r"plan under pr-mdp plans on exact copies"),
    ({"threat": "faults", "attack": "learned", "fault": "drop", "budget": 1}, r"robust_rl\.train\.fault_adversary"),
    ({"threat": "pr-mdp", "attack": "random", "budget": 0.1, "horizon": 5}, r"\['horizon'\] do not apply"),
    ({"threat": "pr-mdp", "attack": "random", "budget": 0.1, "fault": "drop"}, r"fault applies to a faults"),
])
def test_bad_kind_adversary_blocks_are_one_line_errors_naming_the_value(tmp_path, adversary, match):
    with pytest.raises(RecipeError, match=match) as err:
        resolve_recipe(_recipe(tmp_path, LANDER, adversary), LANDER)
    assert "\n" not in str(err.value)


def test_kind_keys_outside_a_kind_block_are_errors():
    with pytest.raises(ValueError, match="'fault' applies to threats of another kind"):
        build_attack({"attack": "random", "budget": 0.1, "fault": "drop"})


def test_faults_and_coupled_blocks_build_the_evaluator_attacks(tmp_path):
    cfg, _, venv = _in_loop(tmp_path, {"threat": "faults", "attack": "random", "fault": "drop", "budget": 1})
    assert cfg["env_id"] == LANDER and venv.attack.fault == "drop" and len(venv.attack.actuators) == 1
    cfg, _, venv = _in_loop(tmp_path, {"threat": "coupled", "attack": "random", "budget": 0.06})
    b = load_threat("coupled").param("step_bound", LANDER)
    assert venv.attack.bounds == (b, 0.06)
    infos = _drive(venv, np.zeros(2), 50)
    assert max(i["delta_l2"] for step in infos for i in step) <= b * (1 + 1e-9)


def test_universal_prmdp_adversary_is_fitted_against_the_learner_and_refitted(tmp_path):
    adversary = {"threat": "pr-mdp", "attack": "universal", "budget": 0.5, "refit_freq": 128, "eval_freq": 128,
                 "eval_episodes": 1}
    cfg = resolve_recipe(_recipe(tmp_path, "Pendulum-v1", adversary), "Pendulum-v1")["adversary"]
    venv = wrap_adversary(build_vec_env("Pendulum-v1", n_envs=2, seed=0, exact=True), cfg, seed=0)
    assert isinstance(venv.attack, UnfittedAttack)
    unfitted = build_attack(cfg, seed=0)
    unfitted.reset(1, venv.action_space)
    with pytest.raises(ValueError, match="fitted against the learner and was not yet"):
        unfitted.perturb(None, np.zeros((1, 3)), np.zeros((1, 1)))
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, n_epochs=1, seed=0, device="cpu",
                policy_kwargs={"net_arch": [8]})
    callbacks = adversary_callbacks(cfg, env_id="Pendulum-v1", seed=0)
    model.learn(256, callback=callbacks)
    attack = venv.attack
    assert isinstance(attack, PRMDPAttack) and isinstance(attack.adversary, FixedAdversary)
    assert attack.alpha == 0.5 and attack.fit["method"] == "grid" and len(attack.fit["grid"]) == 5  # 1 + 2d + 2^d
    assert callbacks[0].refits == 3  # at the start, then after 128 and 256 steps
    assert len(callbacks[1].history) == 2 and np.isfinite(callbacks[1].history[-1]["universal"])


def test_train_cli_path_with_a_prmdp_block(tmp_path):
    from robust_rl.train.runner import train

    recipe = _recipe(tmp_path, "Pendulum-v1", {"threat": "pr-mdp", "attack": "random", "budget": 0.2,
                                               "eval_freq": 10**9},
                     n_steps=64, batch_size=64, n_epochs=1, normalize=True, policy_kwargs={"net_arch": [8]})
    run = train(recipe, "Pendulum-v1", timesteps=128, out=tmp_path / "runs", progress=False)
    config = yaml.safe_load((run / "config.yaml").read_text())
    assert config["hyperparameters"]["adversary"]["kind"] == "pr-mdp"
    assert (run / "done.json").is_file()
