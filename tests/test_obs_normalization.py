"""VecNormalize statistics are applied exactly as SB3 applies them (known answer: SB3's own normalize_obs)."""

import gymnasium as gym
import numpy as np

from robust_rl.agents import load_agent


def test_vecnormalize_is_applied_bit_for_bit_as_sb3_does(tiny_models, tmp_path):
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    src = tiny_models("ppo", "Hopper-v5")
    (tmp_path / "model.zip").write_bytes(src.read_bytes())
    vn = VecNormalize(DummyVecEnv([lambda: gym.make("Hopper-v5")]), clip_obs=5.0)
    g = np.random.default_rng(0)
    vn.obs_rms.mean = g.normal(size=11)
    vn.obs_rms.var = 10.0 ** g.uniform(-9, 1, size=11)  # variances down to 1e-9: where ε sits matters
    vn.save(str(tmp_path / "vecnormalize.pkl"))
    vn.close()
    victim = load_agent(tmp_path / "model.zip")
    obs = vn.obs_rms.mean + g.normal(size=(256, 11)) * np.sqrt(vn.obs_rms.var) * 3
    expected = VecNormalize.load(str(tmp_path / "vecnormalize.pkl"), DummyVecEnv([lambda: gym.make("Hopper-v5")])) \
        .normalize_obs(obs).astype(np.float32)
    assert (np.abs(expected) == 5.0).any() and (np.abs(expected) < 5.0).any()  # clipped and unclipped entries
    assert np.array_equal(victim.normalizer(obs), expected)
    assert np.array_equal(victim.prepare_obs(obs), expected)  # what the policy's forward pass receives
