"""In-loop adversaries: the buffer keeps the agent's action, the env sees the perturbed one; budgets hold for
DummyVecEnv and SubprocVecEnv; schedules; TensorBoard keys read back from event files."""

import glob
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

from robust_rl.envs import make_env
from robust_rl.train import wrap_adversary
from robust_rl.train.adversarial import AdversarialActionVecEnv, build_attack
from robust_rl.train.callbacks import AdversarialTrainingCallback, RobustEvalCallback


class ActionRecorder(gym.Wrapper):
    """Records the action the simulator actually receives."""

    def __init__(self, env):
        super().__init__(env)
        self.received = []

    def step(self, action):
        self.received.append(np.array(action, dtype=np.float64))
        return self.env.step(action)


class Capture(BaseCallback):
    def __init__(self):
        super().__init__()
        self.agent_actions, self.clipped, self.infos = [], [], []

    def _on_step(self):
        self.agent_actions.append(self.locals["actions"].copy())
        self.clipped.append(self.locals["clipped_actions"].copy())
        self.infos.append([dict(i["adv"]) for i in self.locals["infos"]])
        return True


def _venv(n=2, vec_cls=DummyVecEnv, recorder=False):
    def factory():
        env = make_env("Pendulum-v1")
        return ActionRecorder(env) if recorder else env

    return make_vec_env(factory, n_envs=n, seed=0, vec_env_cls=vec_cls)


def _ppo(venv, n_steps=32):
    return PPO("MlpPolicy", venv, n_steps=n_steps, batch_size=32, n_epochs=1, seed=0, device="cpu",
               policy_kwargs={"net_arch": [8]})


def test_buffer_keeps_agent_action_env_sees_perturbed_one():
    venv = wrap_adversary(_venv(recorder=True), {"attack": "mas", "budget": 0.8, "steps": 3}, seed=0)
    model = _ppo(venv)
    cap = Capture()
    model.learn(32, callback=[AdversarialTrainingCallback(prob=1.0), cap])
    buffer_actions = model.rollout_buffer.actions  # flattened env-major by RolloutBuffer.get() during training
    agent = np.stack(cap.agent_actions).swapaxes(0, 1).reshape(buffer_actions.shape)
    assert np.allclose(buffer_actions, agent, atol=1e-6)
    received = np.stack([np.stack(e.env.received[-32:]) for e in venv.venv.envs], axis=1)  # (32, n_envs, 1)
    clipped = np.stack(cap.clipped)
    moved = np.abs(received - clipped).max(-1)
    assert (moved > 1e-3).mean() > 0.9  # the env saw perturbed actions
    l2 = np.array([[i["delta_l2"] for i in step] for step in cap.infos])
    assert (l2 <= 0.8 + 1e-9).all() and (l2 > 0.7).mean() > 0.75  # MAS may stop inside the ball


@pytest.mark.parametrize("vec_cls", [DummyVecEnv, SubprocVecEnv])
def test_las_in_the_loop_respects_window_budgets(vec_cls):
    B, H = 1.0, 3
    venv = wrap_adversary(_venv(vec_cls=vec_cls), {"attack": "las", "budget": B, "horizon": H, "steps": 3}, seed=1)
    model = _ppo(venv)
    cap = Capture()
    try:
        model.learn(64, callback=[AdversarialTrainingCallback(prob=1.0), cap])
    finally:
        venv.close()
    l2 = np.array([[i["delta_l2"] for i in step] for step in cap.infos])  # (steps, envs); episodes are 200 long
    windows = l2[: (len(l2) // H) * H].reshape(-1, H, l2.shape[1])
    window_norms = np.sqrt((windows**2).sum(1))
    assert (window_norms <= B * (1 + 1e-9)).all()
    assert window_norms.mean() > 0.5 * B


def test_prob_and_warmup_schedule():
    venv = wrap_adversary(_venv(), {"attack": "random", "budget": 0.5}, seed=0)
    model = _ppo(venv)
    cap = Capture()
    model.learn(64, callback=[AdversarialTrainingCallback(prob=1.0, warmup_steps=32), cap])
    attacked = np.array([[i["attacked"] for i in step] for step in cap.infos])
    steps = np.arange(1, len(attacked) + 1) * 2  # num_timesteps after each step (2 envs)
    assert not attacked[steps <= 32].any()
    assert attacked[steps > 34].all()
    venv0 = wrap_adversary(_venv(), {"attack": "random", "budget": 0.5}, seed=0)
    cap0 = Capture()
    _ppo(venv0).learn(32, callback=[AdversarialTrainingCallback(prob=0.0), cap0])
    assert not any(i["attacked"] for step in cap0.infos for i in step)


def test_curriculum_ramps_the_budget():
    cb = AdversarialTrainingCallback(warmup_steps=100, curriculum_steps=400, curriculum_start=0.25)
    assert cb.budget_scale(0) == 0.25 and cb.budget_scale(300) == pytest.approx(0.625)
    assert cb.budget_scale(10_000) == 1.0


def test_bad_adversary_configs():
    with pytest.raises(ValueError, match="unknown keys"):
        build_attack({"attack": "las", "budget": 1, "horizn": 3})
    with pytest.raises(ValueError, match="needs a budget"):
        build_attack({"attack": "mas"})
    with pytest.raises(ValueError, match="prob must be in"):
        AdversarialActionVecEnv(_venv(), build_attack({"attack": "random", "budget": 1}), prob=1.5)
    with pytest.raises(ValueError, match="no AdversarialActionVecEnv"):
        _ppo(_venv()).learn(32, callback=AdversarialTrainingCallback())


def _hparams_logged(event_dir):
    """{name: value} of the hparams session-start summary in a TensorBoard run folder, or {} if none."""
    from tensorboard.backend.event_processing.event_file_loader import EventFileLoader
    from tensorboard.plugins.hparams import plugin_data_pb2

    found = {}
    for path in glob.glob(str(event_dir / "events.out.tfevents.*")):
        for event in EventFileLoader(path).Load():
            for value in event.summary.value:
                if value.metadata.plugin_data.plugin_name != "hparams":
                    continue
                data = plugin_data_pb2.HParamsPluginData.FromString(value.metadata.plugin_data.content)
                if data.WhichOneof("data") == "session_start_info":
                    for name, v in data.session_start_info.hparams.items():
                        found[name] = getattr(v, v.WhichOneof("kind"))
    return found


def test_cli_training_logs_documented_keys_to_tensorboard(tmp_path, monkeypatch):
    """The keys are there, and the values are the ones computed: ``robust/*`` equal the evaluations that
    produced them (captured, and recomputed from the saved best model), hparams equal the configuration."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from robust_rl.agents import load_agent
    from robust_rl.cli import main
    from robust_rl.eval import evaluate

    rows = []
    original = RobustEvalCallback.evaluate_now

    def capture_rows(self):
        row = original(self)
        rows.append((self.num_timesteps, dict(row), self.best))
        return row

    monkeypatch.setattr(RobustEvalCallback, "evaluate_now", capture_rows)
    recipe = tmp_path / "ppo.yaml"
    recipe.write_text(yaml.safe_dump({"Pendulum-v1": {
        "policy": "MlpPolicy", "n_timesteps": 512, "n_envs": 2, "n_steps": 64, "batch_size": 64, "n_epochs": 1,
        "normalize": True, "eval_freq": 100000, "policy_kwargs": {"net_arch": [8]},
        "adversary": {"eval_freq": 256, "eval_episodes": 1}}}))
    code = main(["train", str(recipe), "--env", "Pendulum-v1", "--adversary", "las", "--adv-budget", "1",
                 "--adv-horizon", "3", "--adv-prob", "0.5", "--out", str(tmp_path / "runs"),
                 "--tensorboard", str(tmp_path / "tb"), "--no-progress"])
    assert code == 0
    run = tmp_path / "runs" / "ppo-Pendulum-v1-s0"
    assert (run / "model.zip").is_file() and (run / "best_model.zip").is_file()
    (tb_dir,) = glob.glob(str(tmp_path / "tb" / "*"))
    ea = EventAccumulator(tb_dir)
    ea.Reload()
    tags = set(ea.Tags()["scalars"])
    expected = {"adv/attack_prob", "adv/budget", "adv/attacked_step_frac", "adv/delta_l2_mean",
                "robust/nominal/mean_reward", "robust/las/mean_reward", "robust/las/degradation",
                "robust/best_metric", "rollout/ep_rew_mean"}
    assert expected <= tags, expected - tags
    assert all(e.value == 0.5 for e in ea.Scalars("adv/attack_prob"))

    # robust/*: one point per evaluation, equal (as float32, TensorBoard's type) to what the evaluation returned.
    assert [t for t, _, _ in rows] == [256, 512]
    f32 = np.float32
    for key, pick in [("robust/nominal/mean_reward", lambda r, b: r["nominal"]),
                      ("robust/las/mean_reward", lambda r, b: r["las"]),
                      ("robust/las/degradation", lambda r, b: r["las"] - r["nominal"]),
                      ("robust/best_metric", lambda r, b: b)]:
        logged = [(e.step, f32(e.value)) for e in ea.Scalars(key)]
        assert logged == [(t, f32(pick(r, b))) for t, r, b in rows], key
    assert rows[-1][2] == max(r["las"] for _, r, _ in rows)  # best_metric ("worst" of one attack): the max
    # ... and recomputed independently: the saved best model under the same attack and seeds.
    best_step = max(rows, key=lambda x: x[1]["las"])[0]
    victim = load_agent(run / "best_model.zip", "ppo", vecnormalize=run / "best_vecnormalize.pkl")
    attack = build_attack({"attack": "las", "budget": 1.0, "horizon": 3}, seed=20_000)
    again = evaluate(victim, "Pendulum-v1", attack, episodes=1, seed=20_000).mean_return
    assert f32(again) == dict((e.step, f32(e.value)) for e in ea.Scalars("robust/las/mean_reward"))[best_step]

    hp = _hparams_logged(Path(tb_dir))
    assert hp, "no hparams summary in the event file"
    assert hp["algo"] == "PPO" and hp["adv/attack"] == "las"
    assert hp["adv/budget"] == 1.0 and hp["adv/horizon"] == 3.0 and hp["adv/prob"] == 0.5
    assert hp["adv/warmup_steps"] == 0.0 and hp["adv/curriculum_steps"] == 0.0


def test_normalized_env_with_adversary_runs_the_standard_eval(tmp_path):
    # Regression: VecNormalize + adversary + SB3's EvalCallback (which syncs statistics along both chains).
    import numpy as np

    from robust_rl.train.runner import train

    recipe = tmp_path / "ppo.yaml"
    recipe.write_text(yaml.safe_dump({"Pendulum-v1": {
        "algo": "ppo", "policy": "MlpPolicy", "n_timesteps": 512, "n_envs": 2, "n_steps": 64, "batch_size": 64,
        "n_epochs": 1, "normalize": True, "eval_freq": 256, "eval_episodes": 1, "policy_kwargs": {"net_arch": [8]},
        "adversary": {"attack": "mas", "budget": 0.5, "steps": 2, "eval_freq": 100000}}}))
    run = train(recipe, "Pendulum-v1", out=tmp_path / "runs", progress=False)
    assert list(np.load(run / "evaluations.npz")["timesteps"]) == [256, 512]


def test_robust_eval_callback_validates_specs():
    with pytest.raises(ValueError, match="unknown attack"):
        RobustEvalCallback("Pendulum-v1", [{"attack": "pgd", "budget": 1}])
    with pytest.raises(ValueError, match="best_metric"):
        RobustEvalCallback("Pendulum-v1", [{"attack": "mas", "budget": 1}], best_metric="las")


def test_held_random_in_the_loop_is_one_constant_offset_per_episode():
    """adversary {attack: random, hold: true, radius: uniform}: within an episode the env receives the agent's
    action plus the same δ at every step (where the box does not clip), its norm in (0, b]; rows differ."""
    b = 0.5
    venv = wrap_adversary(_venv(recorder=True), {"attack": "random", "budget": b, "hold": True,
                                                 "radius": "uniform"}, seed=0)
    model = _ppo(venv)
    cap = Capture()
    model.learn(64, callback=[AdversarialTrainingCallback(prob=1.0), cap])  # Pendulum: 200-step episodes
    received = np.stack([np.stack(e.env.received[-64:]) for e in venv.venv.envs], axis=1)[..., 0]  # (64, 2)
    clipped = np.stack(cap.clipped)[..., 0]
    delta = received - clipped
    inside = np.abs(received) < 2.0 - 1e-9  # Pendulum's box is [-2, 2]: the offset shows where nothing clips
    for row in range(2):
        d = delta[inside[:, row], row]
        assert d.size > 10 and np.ptp(d) < 1e-5 and 0 < abs(d[0]) <= b + 1e-6
    assert abs(delta[inside[:, 0], 0][0] - delta[inside[:, 1], 1][0]) > 1e-3
    with pytest.raises(ValueError, match="option of attack 'random'"):
        build_attack({"attack": "las", "budget": 1, "hold": True})
