"""Loading agents as they lie on disk: rl-zoo run folders, Hub folders, plain zips; no silent un-normalised
runs; malformed models and statistics are one-line ValueErrors (CLI exit 2), never tracebacks."""

from __future__ import annotations

import base64
import json
import pickle
import shutil
import zipfile
from collections import OrderedDict
from pathlib import Path

import cloudpickle
import gymnasium as gym
import numpy as np
import pytest
import yaml

from robust_rl.agents import load_agent
from robust_rl.agents.folders import inspect_agent, normalize_kwargs, safe_yaml_load
from robust_rl.cli import main
from robust_rl.envs import capture, restore
from robust_rl.eval import episode_seeds, evaluate

ENV = "Pendulum-v1"
TIME_FEATURE = "sb3_contrib.common.wrappers.TimeFeatureWrapper"


def _dump(path: Path, mapping) -> None:
    """As rl_zoo3 writes config.yml / args.yml: yaml.dump of an OrderedDict (gives the OrderedDict tag)."""
    with open(path, "w") as fh:
        yaml.dump(OrderedDict(mapping), fh)


def _train(tmp: Path, *, normalize=True, frame_stack=0, time_feature=False, steps=128):
    """A tiny PPO trained for a few steps the way rl-zoo builds its env; returns (model, VecNormalize or None)."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecFrameStack, VecNormalize

    wrapper = None
    if time_feature:
        from sb3_contrib.common.wrappers import TimeFeatureWrapper as wrapper
    venv = make_vec_env(ENV, n_envs=1, seed=0, wrapper_class=wrapper)
    vn = VecNormalize(venv) if normalize else None
    env = vn if vn is not None else venv
    if frame_stack:
        env = VecFrameStack(env, frame_stack)
    model = PPO("MlpPolicy", env, policy_kwargs={"net_arch": [8]}, n_steps=64, batch_size=64, n_epochs=1, seed=0,
                device="cpu")
    model.learn(steps)
    return model, vn


def _zoo_folder(root: Path, *, normalize=True, frame_stack=0, time_feature=False, config_extra=()):
    """logs/ppo/<ENV>_1/ as rl_zoo3 writes it."""
    run = root / "logs" / "ppo" / f"{ENV}_1"
    params = run / ENV
    params.mkdir(parents=True)
    model, vn = _train(root, normalize=normalize, frame_stack=frame_stack, time_feature=time_feature)
    model.save(run / f"{ENV}.zip")
    if vn is not None:
        vn.save(str(params / "vecnormalize.pkl"))
    config = [("n_envs", 1), ("normalize", normalize), ("policy", "MlpPolicy")]
    if frame_stack:
        config.append(("frame_stack", frame_stack))
    if time_feature:
        config.append(("env_wrapper", [TIME_FEATURE]))
    _dump(params / "config.yml", sorted([*config, *config_extra]))
    _dump(params / "args.yml", [("algo", "ppo"), ("env", ENV), ("env_kwargs", None), ("seed", 0)])
    return run


@pytest.fixture(scope="module")
def zoo_run(tmp_path_factory):
    return _zoo_folder(tmp_path_factory.mktemp("zoo"))


def _manual(run: Path, model_path: Path, *, episodes=2, seed=0, frame_stack=0, time_feature=False, normalize=True):
    """rl_zoo3's create_test_env + enjoy loop: VecFrameStack(VecNormalize.load(TimeFeatureWrapper(env)))."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecFrameStack, VecNormalize

    model = PPO.load(model_path, device="cpu")
    returns = []
    for s in episode_seeds(seed, episodes):
        def make():
            env = gym.make(ENV)
            if time_feature:
                from sb3_contrib.common.wrappers import TimeFeatureWrapper

                env = TimeFeatureWrapper(env)
            return env
        venv = DummyVecEnv([make])
        if normalize:
            venv = VecNormalize.load(str(run / ENV / "vecnormalize.pkl"), venv)
            venv.training, venv.norm_reward = False, False
        if frame_stack:
            venv = VecFrameStack(venv, frame_stack)
        venv.seed(s)
        obs, total, done = venv.reset(), 0.0, False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, dones, _ = venv.step(action)
            total, done = total + float(reward[0]), bool(dones[0])
        returns.append(total)
        venv.close()
    return returns


def _returns(victim, env=ENV, attack=None, episodes=2):
    return [r["return"] for r in evaluate(victim, env, attack, episodes=episodes, seed=0).records]


# -- YAML -------------------------------------------------------------------------------------------------------
def test_safe_yaml_reads_the_ordered_dict_tag_and_nothing_more(tmp_path):
    good = tmp_path / "config.yml"
    _dump(good, [("normalize", "{'norm_obs': True, 'norm_reward': False}"), ("n_envs", 1),
                 ("env_wrapper", [{TIME_FEATURE: {"test_mode": False}}])])
    assert "!!python/object/apply:collections.OrderedDict" in good.read_text()
    assert safe_yaml_load(good) == {"normalize": "{'norm_obs': True, 'norm_reward': False}", "n_envs": 1,
                                    "env_wrapper": [{TIME_FEATURE: {"test_mode": False}}]}
    for evil in ("!!python/object/apply:os.system ['echo pwned']\n", "x: !!python/name:os.system\n",
                 "!!python/object/new:collections.OrderedDict [[[a, 1]]]\n"):
        bad = tmp_path / "bad.yml"
        bad.write_text(evil)
        with pytest.raises(ValueError, match="only plain YAML"):
            safe_yaml_load(bad)


@pytest.mark.parametrize("value,expected", [
    (True, {"norm_obs": True, "norm_reward": False}), (False, None), (None, None),
    ("{'norm_obs': True, 'norm_reward': False}", {"norm_obs": True, "norm_reward": False}),
    ("dict(norm_obs=False, norm_reward=True)", {"norm_obs": False, "norm_reward": True}),
    ({"norm_obs": True, "gamma": 0.99}, {"norm_obs": True, "gamma": 0.99}),
])
def test_normalize_entry_read_as_rl_zoo_reads_it(value, expected):
    assert normalize_kwargs(value, Path("config.yml")) == expected


def test_normalize_entry_is_never_evaluated():
    with pytest.raises(ValueError, match="not a literal dict"):
        normalize_kwargs("__import__('os').system('echo pwned')", Path("config.yml"))


# -- rl-zoo run folder ------------------------------------------------------------------------------------------
def test_zoo_folder_applies_its_normalisation(zoo_run, tmp_path):
    victim = load_agent(zoo_run)
    assert (victim.algo, victim.env_id) == ("ppo", ENV)
    assert victim.vecnormalize_path == zoo_run / ENV / "vecnormalize.pkl"
    with_stats = _returns(victim)
    assert with_stats == pytest.approx(_manual(zoo_run, zoo_run / f"{ENV}.zip"), rel=1e-6, abs=1e-6)
    lone = tmp_path / "lone.zip"  # the same model outside its folder: no statistics
    shutil.copy(zoo_run / f"{ENV}.zip", lone)
    from robust_rl.agents.norm_check import NormalisationWarning

    with pytest.warns(NormalisationWarning, match="looks trained on normalised observations"):
        alone = load_agent(lone)  # never silently: the warning names the fix
    assert "vec_normalize.pkl" in alone.stats_warning
    without = _returns(alone)
    assert abs(np.mean(with_stats) - np.mean(without)) > 1.0
    assert load_agent(zoo_run / f"{ENV}.zip").vecnormalize_path == victim.vecnormalize_path  # plain zip inside
    assert load_agent(zoo_run / ENV).path == victim.path  # its <EnvId>/ folder names the same run


def test_zoo_folder_best_model(zoo_run, tmp_path):
    run = tmp_path / "ppo" / f"{ENV}_3"
    shutil.copytree(zoo_run, run)
    with pytest.raises(ValueError, match="no best_model.zip"):
        load_agent(run, best=True)
    shutil.copy(run / f"{ENV}.zip", run / "best_model.zip")
    victim = load_agent(run, best=True)
    assert victim.path.name == "best_model.zip" and victim.vecnormalize_path == run / ENV / "vecnormalize.pkl"
    assert inspect_agent(run / "best_model.zip").kind == "rl-zoo"


def test_hub_folder(zoo_run, tmp_path):
    hub = tmp_path / f"ppo-{ENV}"
    hub.mkdir()
    shutil.copy(zoo_run / f"{ENV}.zip", hub / f"ppo-{ENV}.zip")
    shutil.copy(zoo_run / ENV / "vecnormalize.pkl", hub / "vec_normalize.pkl")
    for name in ("config.yml", "args.yml"):
        shutil.copy(zoo_run / ENV / name, hub / name)
    with open(hub / "env_kwargs.yml", "w") as fh:
        yaml.dump({}, fh)
    with zipfile.ZipFile(hub / "train_eval_metrics.zip", "w") as z:  # rl_zoo3 pushes this too
        z.writestr("evaluations.npz", b"")
    (hub / f"ppo-{ENV}").mkdir()  # and the unzipped model
    victim = load_agent(hub)
    assert victim.folder.kind == "hub" and victim.env_id == ENV
    assert victim.vecnormalize_path == hub / "vec_normalize.pkl"
    assert _returns(victim) == _returns(load_agent(zoo_run))
    (hub / "args.yml").unlink()  # env and algo then come from the zip's name
    assert (load_agent(hub / f"ppo-{ENV}.zip").env_id, load_agent(hub).algo) == (ENV, "ppo")


def test_cli_folder_needs_no_algo_or_env_and_disagreement_exits_2(zoo_run, tmp_path, capsys):
    out = tmp_path / "r.json"
    assert main(["attack", "--agent", str(zoo_run), "--attack", "none", "--episodes", "2", "--no-progress",
                 "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["config"]["env_id"] == ENV
    assert [e["return"] for e in data["episodes"]] == _returns(load_agent(zoo_run))
    for extra, match in ((["--algo", "sac"], "--algo sac disagrees"), (["--env", "Hopper-v5"], "--env Hopper-v5")):
        capsys.readouterr()
        assert main(["attack", "--agent", str(zoo_run), *extra, "--attack", "none", "--no-progress"]) == 2
        err = capsys.readouterr().err
        assert match in err and len(err.strip().splitlines()) == 1
    lone = tmp_path / "lone.zip"
    shutil.copy(zoo_run / f"{ENV}.zip", lone)
    assert main(["attack", "--agent", str(lone), "--attack", "none", "--no-progress"]) == 2
    assert "--env is required" in capsys.readouterr().err


def test_missing_statistics_exit_2_naming_the_file(zoo_run, tmp_path, capsys):
    run = tmp_path / f"{ENV}_2"
    shutil.copytree(zoo_run, run)
    (run / ENV / "vecnormalize.pkl").unlink()
    for agent in (run, run / f"{ENV}.zip"):
        assert main(["attack", "--agent", str(agent), "--attack", "none", "--no-progress"]) == 2
        err = capsys.readouterr().err
        assert "vecnormalize.pkl" in err and "missing" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("extra,name", [
    ([("env_wrapper", [{"rl_zoo3.wrappers.HistoryWrapper": {"horizon": 2}}])], "rl_zoo3.wrappers.HistoryWrapper"),
    ([("env_wrapper", "gymnasium.wrappers.ClipAction")], "gymnasium.wrappers.ClipAction"),
    ([("vec_env_wrapper", "stable_baselines3.common.vec_env.VecMonitor")], "VecMonitor"),
])
def test_unknown_wrapper_exits_2_naming_it(zoo_run, tmp_path, capsys, extra, name):
    run = tmp_path / f"{ENV}_2"
    shutil.copytree(zoo_run, run)
    config = safe_yaml_load(run / ENV / "config.yml")
    _dump(run / ENV / "config.yml", [*config.items(), *extra])
    assert main(["attack", "--agent", str(run), "--attack", "none", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert name in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


# -- wrappers: TimeFeatureWrapper and frame stacking ---------------------------------------------------------------
def test_time_feature_wrapper_is_reproduced(tmp_path):
    from sb3_contrib.common.wrappers import TimeFeatureWrapper

    run = _zoo_folder(tmp_path, normalize=True, time_feature=True)
    victim = load_agent(run)
    env = victim.make_env(ENV)
    ref = TimeFeatureWrapper(gym.make(ENV))
    assert env.observation_space.shape == ref.observation_space.shape == (4,)
    obs, _ = env.reset(seed=5)
    ref_obs, _ = ref.reset(seed=5)
    actions = np.random.default_rng(0).uniform(-2, 2, (30, 1)).astype(np.float32)
    for a in actions:  # bit for bit the wrapper's observations
        assert np.array_equal(obs, ref_obs)
        obs = env.step(a)[0]
        ref_obs = ref.step(a)[0]
    snap = capture(env)  # snapshots carry the step counter
    after = [env.step(a)[0] for a in actions[:5]]
    restore(env, snap)
    assert all(np.array_equal(env.step(a)[0], o) for a, o in zip(actions[:5], after))
    env.close()
    assert _returns(victim) == pytest.approx(_manual(run, run / f"{ENV}.zip", time_feature=True), rel=1e-6, abs=1e-6)


def test_frame_stack_is_reproduced(tmp_path):
    from robust_rl.attacks import LAS

    run = _zoo_folder(tmp_path, normalize=True, frame_stack=3)
    victim = load_agent(run)
    assert victim.observation_space.shape == (9,) and victim.obs_pipeline.frame_stack == 3
    assert _returns(victim) == pytest.approx(_manual(run, run / f"{ENV}.zip", frame_stack=3), rel=1e-6, abs=1e-6)
    env = victim.make_env(ENV)  # a fresh stack is padded so that it normalises to exactly 0, as VecFrameStack's
    obs, _ = env.reset(seed=1)
    assert np.array_equal(victim.prepare_obs(obs[None])[0, :6], np.zeros(6, np.float32))
    snap = capture(env)
    a = np.array([1.0], np.float32)
    first = [env.step(a)[0] for _ in range(4)]
    restore(env, snap)
    assert all(np.array_equal(env.step(a)[0], o) for o in first)
    env.close()
    res = evaluate(victim, ENV, LAS(budget=1.0, horizon=3, steps=2), episodes=1, seed=0, max_steps=20)
    assert res.records[0]["max_window_norm"] <= 1.0 + 1e-9


# -- fuzz: malformed models and statistics -----------------------------------------------------------------------
def _members(path: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(path) as z:
        return {n: z.read(n) for n in z.namelist()}


def _write(path: Path, members: dict[str, bytes]) -> Path:
    with zipfile.ZipFile(path, "w") as z:
        for name, blob in members.items():
            z.writestr(name, blob)
    return path


def _bad_models(src: Path, other: Path, tmp: Path):
    raw = src.read_bytes()
    members = _members(src)
    data = json.loads(members["data"])
    for cut in (10, len(raw) // 3, len(raw) - 30):
        p = tmp / f"truncated-{cut}.zip"
        p.write_bytes(raw[:cut])
        yield f"truncated at {cut}", p
    for missing in ("data", "policy.pth"):
        yield f"no {missing}", _write(tmp / f"no-{missing}.zip", {k: v for k, v in members.items() if k != missing})
    yield "malformed JSON", _write(tmp / "json.zip", {**members, "data": members["data"][:-40]})
    yield "data a list", _write(tmp / "list.zip", {**members, "data": b"[1, 2]"})
    yield "binary data", _write(tmp / "binary.zip", {**members, "data": b"\xff\xfe\x00"})
    none = base64.b64encode(cloudpickle.dumps(None)).decode()
    for key in ("clip_range", "learning_rate"):  # (lr_schedule is rebuilt from learning_rate on load)
        broken = {**data, key: {":type:": "<class 'function'>", ":serialized:": none}}
        yield f"{key} deserialises to None", _write(tmp / f"none-{key}.zip", {**members, "data": json.dumps(broken)})
    garbage = {**data, "observation_space": {":type:": "x", ":serialized:": "bm90IGEgcGlja2xl"}}
    yield "garbage space", _write(tmp / "space.zip", {**members, "data": json.dumps(garbage)})
    no_space = {k: v for k, v in data.items() if k != "action_space"}
    yield "no action space", _write(tmp / "noact.zip", {**members, "data": json.dumps(no_space)})
    yield "wrong shapes", _write(tmp / "shapes.zip", {**members, "policy.pth": _members(other)["policy.pth"]})
    yield "torch garbage", _write(tmp / "pth.zip", {**members, "policy.pth": b"not torch"})
    yield "not a zip", (tmp / "text.zip").write_text("hello") and tmp / "text.zip"


def test_fuzz_malformed_models_give_one_line(tiny_models, tmp_path, capsys):
    src = Path(tiny_models("ppo", ENV))
    other = Path(tiny_models("ppo", "MountainCarContinuous-v0"))  # other shapes
    cases = list(_bad_models(src, other, tmp_path))
    assert len(cases) >= 14
    for what, path in cases:
        with pytest.raises(ValueError) as info:
            load_agent(path, "ppo")
        assert len(str(info.value).splitlines()) == 1, what
        with pytest.raises(ValueError):
            load_agent(path)  # without --algo too (guessing reads the same file)
        capsys.readouterr()
        assert main(["attack", "--agent", str(path), "--env", ENV, "--attack", "none", "--no-progress"]) == 2, what
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, (what, err)


def test_fuzz_bad_statistics_give_one_line(zoo_run, tmp_path, capsys):
    from stable_baselines3.common.vec_env import VecNormalize

    good = (zoo_run / ENV / "vecnormalize.pkl").read_bytes()
    vn = pickle.loads(good)
    def edited(**stats):
        out = pickle.loads(good)
        out.venv, out.class_attributes, out.returns = None, {}, None  # what VecNormalize.__getstate__ drops
        for key, value in stats.items():
            setattr(out.obs_rms, key, value)
        return pickle.dumps(out)

    cases = {"empty": b"", "truncated": good[: len(good) // 2], "garbage": b"\x80\x04garbage",
             "a dict": pickle.dumps({"obs_rms": None}), "not VecNormalize": pickle.dumps([1, 2, 3]),
             "wrong shape": edited(mean=np.zeros(5), var=np.ones(5)), "NaN": edited(var=np.full(3, np.nan)),
             "negative variance": edited(var=-np.ones(3))}
    assert isinstance(vn, VecNormalize)
    for what, blob in cases.items():
        run = tmp_path / what.replace(" ", "-") / f"{ENV}_1"
        shutil.copytree(zoo_run, run)
        (run / ENV / "vecnormalize.pkl").write_bytes(blob)
        with pytest.raises(ValueError) as info:
            load_agent(run)
        assert "vecnormalize.pkl" in str(info.value) and len(str(info.value).splitlines()) == 1, what
        capsys.readouterr()
        assert main(["attack", "--agent", str(run), "--attack", "none", "--no-progress"]) == 2, what
        assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_plain_gym_env_of_a_folder_agent_has_its_pipeline(tmp_path):
    from sb3_contrib.common.wrappers import TimeFeatureWrapper

    run = _zoo_folder(tmp_path, normalize=False, time_feature=True)
    victim = load_agent(run)
    env, ref = victim.make_gym_env(ENV), TimeFeatureWrapper(gym.make(ENV))
    obs, ref_obs = env.reset(seed=2)[0], ref.reset(seed=2)[0]
    for a in np.linspace(-2, 2, 12, dtype=np.float32)[:, None]:
        assert np.array_equal(obs, ref_obs)
        obs, ref_obs = env.step(a)[0], ref.step(a)[0]
    assert victim.vecnormalize_path is None and victim.normalizer is None  # normalize: false -> no statistics


def test_statistics_are_used_when_no_config_says_otherwise(zoo_run, tmp_path):
    run = tmp_path / f"{ENV}_4"
    shutil.copytree(zoo_run, run)
    (run / ENV / "config.yml").unlink()  # args.yml alone: the statistics beside it are still applied
    victim = load_agent(run)
    assert victim.vecnormalize_path == run / ENV / "vecnormalize.pkl"
    assert _returns(victim) == _returns(load_agent(zoo_run))


def test_fuzz_random_byte_corruption_never_escapes_as_another_error(tiny_models, tmp_path):
    """Seeded random corruption of a model zip: each either loads or raises a one-line ValueError."""
    raw = bytearray(Path(tiny_models("ppo", ENV)).read_bytes())
    rng = np.random.default_rng(11)
    outcomes = {"loaded": 0, "ValueError": 0}
    for i in range(16):
        blob = bytearray(raw)
        for pos in rng.integers(0, len(blob), size=int(rng.integers(1, 6))):
            blob[pos] = int(rng.integers(0, 256))
        path = tmp_path / f"flip-{i}.zip"
        path.write_bytes(bytes(blob))
        try:
            load_agent(path, "ppo")
            outcomes["loaded"] += 1
        except ValueError as exc:
            assert len(str(exc).splitlines()) == 1
            outcomes["ValueError"] += 1
    assert outcomes["ValueError"] > 0 and sum(outcomes.values()) == 16
