"""Training runner: recipes (validation, schedules), run folders, resume after a kill."""

import json
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

from robust_rl.train.recipes import LinearSchedule, RecipeError, resolve_recipe, split_recipe
from robust_rl.train.runner import train


def _recipe(tmp_path, **over):
    entry = {"policy": "MlpPolicy", "n_timesteps": 1024, "n_envs": 2, "n_steps": 64, "batch_size": 64,
             "n_epochs": 1, "normalize": True, "eval_freq": 512, "eval_episodes": 1, "checkpoint_freq": 256,
             "learning_rate": {"schedule": "linear", "initial": 3e-4},
             "policy_kwargs": {"net_arch": {"pi": [8], "vf": [8]}, "activation_fn": "tanh"}}
    entry.update(over)
    path = tmp_path / "ppo.yaml"
    path.write_text(yaml.safe_dump({"default": {"eval_episodes": 2}, "Pendulum-v1": entry}))
    return path


def test_recipe_resolution_and_validation(tmp_path):
    from stable_baselines3 import PPO

    hp = resolve_recipe(_recipe(tmp_path), "Pendulum-v1")
    assert hp["algo"] == "ppo" and hp["eval_episodes"] == 1  # the env entry overrides default:
    hp.pop("algo")
    runner, kwargs = split_recipe(hp, PPO)
    assert isinstance(kwargs["learning_rate"], LinearSchedule) and kwargs["learning_rate"](0.5) == 1.5e-4
    assert kwargs["policy_kwargs"]["activation_fn"].__name__ == "Tanh"
    with pytest.raises(RecipeError, match="n_stepz"):
        split_recipe({**hp, "n_stepz": 3}, PPO)
    with pytest.raises(RecipeError, match="activation_fn"):
        split_recipe({**hp, "policy_kwargs": {"activation_fn": "swish9"}}, PPO)
    with pytest.raises(RecipeError, match="no entry for 'Hopper-v5'"):
        path = tmp_path / "x.yaml"
        path.write_text(yaml.safe_dump({"Pendulum-v1": {}}))
        resolve_recipe(path, "Hopper-v5")


def test_run_folder_contents(tmp_path):
    run = train(_recipe(tmp_path), "Pendulum-v1", seed=3, out=tmp_path / "runs", progress=False)
    assert run.name == "ppo-Pendulum-v1-s3"
    for name in ("config.yaml", "command.txt", "model.zip", "vecnormalize.pkl", "evaluations.npz", "done.json"):
        assert (run / name).is_file(), name
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    assert cfg["seed"] == 3 and cfg["hyperparameters"]["n_steps"] == 64
    assert json.loads((run / "done.json").read_text())["num_timesteps"] >= 1024
    evals = np.load(run / "evaluations.npz")
    assert list(evals["timesteps"]) == [512, 1024]
    # A finished run is not retrained.
    mtime = (run / "model.zip").stat().st_mtime_ns
    train(_recipe(tmp_path), "Pendulum-v1", seed=3, out=tmp_path / "runs", progress=False)
    assert (run / "model.zip").stat().st_mtime_ns == mtime


def _policy_state(model_or_zip):
    """The policy's weights as numpy arrays (from a live model or a saved zip)."""
    from stable_baselines3 import PPO

    model = PPO.load(model_or_zip, device="cpu") if not hasattr(model_or_zip, "policy") else model_or_zip
    return {k: v.detach().cpu().numpy().copy() for k, v in model.policy.state_dict().items()}


def _same_state(a, b):
    return a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


def test_killed_training_resumes_from_its_last_checkpoint(tmp_path, monkeypatch):
    """Kill a CLI run after its first checkpoint; resume it. The resumed ``learn`` starts from the checkpoint's
    step count, weights and normalisation statistics (a restart from scratch starts at 0 with fresh weights
    and fails here). An uninterrupted run with the same seed passes through the same checkpoint bit for bit,
    ends at the same step count and evaluates at the same steps; after the checkpoint the two diverge (a resume
    starts fresh episodes and RNG streams, README)."""
    from stable_baselines3 import PPO

    import robust_rl.train.runner as runner

    # checkpoint_freq is not a multiple of the 128-step rollout: checkpoints land on rollout boundaries anyway,
    # so the resumed run ends where an uninterrupted one does (ceil(3000 / 128) * 128 = 3072 steps).
    recipe = _recipe(tmp_path, n_timesteps=3000, checkpoint_freq=1000, eval_freq=1000)
    out = tmp_path / "runs"
    cmd = [sys.executable, "-m", "robust_rl.cli", "train", str(recipe), "--env", "Pendulum-v1", "--out", str(out),
           "--no-progress"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ckpts = out / "ppo-Pendulum-v1-s0" / "checkpoints"
    deadline = time.time() + 180
    while time.time() < deadline and not list(ckpts.glob("step-*/meta.json")):
        time.sleep(0.05)
    proc.kill()
    proc.wait()
    done = sorted(ckpts.glob("step-*/meta.json"))
    assert done, "no checkpoint before the kill"
    assert not (out / "ppo-Pendulum-v1-s0" / "done.json").exists(), "the run finished before the kill"
    latest = done[-1].parent
    resumed_from = json.loads(done[-1].read_text())["num_timesteps"]
    assert 0 < resumed_from < 3000 and resumed_from % 128 == 0
    ckpt_weights = _policy_state(latest / "model.zip")
    with open(latest / "vecnormalize.pkl", "rb") as fh:
        import pickle

        ckpt_obs_mean = pickle.load(fh).obs_rms.mean.copy()

    starts = []  # what each learn() call starts from
    original_learn = PPO.learn

    def spy_learn(self, *args, **kwargs):
        starts.append((self.num_timesteps, _policy_state(self), self.get_vec_normalize_env().obs_rms.mean.copy()))
        return original_learn(self, *args, **kwargs)

    saved = {}  # step -> weights of every checkpoint an uninterrupted run writes
    original_save = runner._Checkpointer.save

    def spy_save(self, model, *args, **kwargs):
        saved[int(model.num_timesteps)] = _policy_state(model)
        return original_save(self, model, *args, **kwargs)

    monkeypatch.setattr(PPO, "learn", spy_learn)
    run = train(recipe, "Pendulum-v1", seed=0, out=out, progress=False)  # the resume, in-process
    (steps0, weights0, obs_mean0), = starts
    assert steps0 == resumed_from
    assert _same_state(weights0, ckpt_weights)
    assert np.array_equal(obs_mean0, ckpt_obs_mean)
    final = json.loads((run / "done.json").read_text())
    assert final["num_timesteps"] == 3072  # continued from the checkpoint, not restarted, same step count
    evals = np.load(run / "evaluations.npz")
    assert list(evals["timesteps"]) == [1000, 2000, 3000]  # the same schedule as an uninterrupted run

    monkeypatch.setattr(runner._Checkpointer, "save", spy_save)
    whole = train(recipe, "Pendulum-v1", seed=0, out=tmp_path / "whole", progress=False)
    assert starts[1][0] == 0 and not _same_state(starts[1][1], ckpt_weights)  # a fresh start looks like this
    assert _same_state(saved[resumed_from], ckpt_weights)  # bit for bit up to the checkpoint
    assert json.loads((whole / "done.json").read_text())["num_timesteps"] == 3072
    assert list(np.load(whole / "evaluations.npz")["timesteps"]) == [1000, 2000, 3000]


def test_fine_tuning_applies_the_recipe_to_the_loaded_model(tmp_path):
    from stable_baselines3 import PPO

    base = train(_recipe(tmp_path), "Pendulum-v1", seed=0, out=tmp_path / "runs", progress=False)
    tuned_recipe = tmp_path / "tune.yaml"
    tuned_recipe.write_text(yaml.safe_dump({"Pendulum-v1": {
        "algo": "ppo", "policy": "MlpPolicy", "n_timesteps": 256, "n_envs": 2, "n_steps": 32, "batch_size": 32,
        "n_epochs": 3, "normalize": True, "eval_freq": 256, "eval_episodes": 1, "learning_rate": 1e-5,
        "init_from": str(base / "model.zip")}}))
    run = train(tuned_recipe, "Pendulum-v1", seed=0, out=tmp_path / "runs", name="tuned", progress=False)
    model = PPO.load(run / "model.zip")
    assert model.n_steps == 32 and model.n_epochs == 3 and model.learning_rate == 1e-5
    assert model.num_timesteps == 256  # counted from the start of the fine-tuning
    assert (run / "vecnormalize.pkl").is_file()  # statistics carried over from the base run, then updated


def test_cpu_budget_stops_training_and_is_recorded(tmp_path):
    run = train(_recipe(tmp_path, n_timesteps=10_000_000), "Pendulum-v1", seed=0, out=tmp_path / "runs",
                progress=False, cpu_budget=3.0)
    done = json.loads((run / "done.json").read_text())
    assert done["stopped_by_cpu_budget"] and done["num_timesteps"] < 10_000_000
    assert done["cpu_s"] >= 3.0 and (run / "model.zip").is_file()


def test_training_envs_have_no_render_mode_and_the_same_dynamics():
    """SB3's make_vec_env would build render_mode="rgb_array" envs: LunarLander then piles up particle bodies
    (~5x the CPU per step). The runner asks for none; the lander's trajectory is bit-identical either way (the
    particles collide with the moon only), so this changes speed, not training."""
    import gymnasium as gym
    import numpy as np

    from robust_rl.train.runner import build_vec_env

    venv = build_vec_env("LunarLanderContinuous-v3", n_envs=1, seed=0)
    assert venv.envs[0].unwrapped.render_mode is None
    asked = build_vec_env("LunarLanderContinuous-v3", n_envs=1, seed=0, env_kwargs={"render_mode": "rgb_array"})
    assert asked.envs[0].unwrapped.render_mode == "rgb_array"  # a recipe's own choice wins
    venv.close(), asked.close()
    trajectories = []
    for mode in (None, "rgb_array"):
        env, rng = gym.make("LunarLanderContinuous-v3", render_mode=mode), np.random.default_rng(0)
        obs, _ = env.reset(seed=3)
        out = [obs]
        for _ in range(300):
            obs, _r, term, trunc, _ = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
            out.append(obs)
            if term or trunc:
                break
        particles = len(env.unwrapped.particles)
        env.close()
        trajectories.append((np.array(out), particles))
    (plain, none_particles), (rendered, rgb_particles) = trajectories
    assert none_particles == 0 and rgb_particles > 50  # what the render mode costs
    np.testing.assert_array_equal(plain, rendered)
