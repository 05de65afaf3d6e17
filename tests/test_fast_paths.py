"""The fast paths that copy a library, checked against the installed library itself (not against copies of old
code), and their guards:

- ``envs/mujoco_batch``: the batched step against gymnasium's own ``env.unwrapped.step`` on seeded random
  states and actions of every env it covers, bit for bit, and the source fingerprint that switches it off for
  another gymnasium;
- ``agents/fast_mlp``: the numpy actor against SB3's forward (``predict``, ``get_distribution(...).mode()``,
  and SB3's own code run in float64) for PPO and A2C with every supported activation, and the check that
  switches it off when SB3's forward differs;
- ``attacks/gradients``: the one-row descent (plain Python since the ``exec``'d source text went) against
  digests of its outputs recorded with the code before, and against the array loop;
- ``envs/virtual``: the single env's look-ahead path is a rule on the step count (no timings).
"""

from __future__ import annotations

import hashlib
import struct
import warnings
import zlib

import gymnasium as gym
import mujoco
import numpy as np
import pytest
import torch
import torch.nn as nn
from gymnasium.spaces import Box

from robust_rl.agents import fast_mlp
from robust_rl.agents.gaussian_grad import GaussianGrad
from robust_rl.attacks import MAS, gradients
from robust_rl.envs import mujoco_batch, virtual

# -- mujoco_batch against gymnasium ------------------------------------------------------------------------------
MUJOCO = [("Hopper-v5", {}), ("Walker2d-v5", {}), ("HalfCheetah-v5", {}),
          ("Hopper-v5", {"exclude_current_positions_from_observation": False, "ctrl_cost_weight": 0.01,
                         "healthy_reward": 0.5, "healthy_z_range": (0.9, 2.0), "healthy_state_range": (-5.0, 5.0)}),
          ("Walker2d-v5", {"terminate_when_unhealthy": False, "forward_reward_weight": 2.0}),
          ("HalfCheetah-v5", {"exclude_current_positions_from_observation": False, "frame_skip": 3})]
FULL = mujoco.mjtState.mjSTATE_INTEGRATION  # everything mj_step reads (the solver's warm start included)


def _state(model, data):
    out = np.empty(mujoco.mj_stateSize(model, FULL))
    mujoco.mj_getState(model, data, out, FULL)
    return out


def _random_states(env, rng, n):
    """``n`` (qpos, qvel): reset states pushed far (heights and angles out of the healthy ranges, speeds past the
    observation's ±10 clip) or a little, so every branch of the step is taken."""
    base = env.unwrapped
    for k in range(n):
        env.reset(seed=int(rng.integers(2**31)))
        scale = (0.01, 0.3, 1.5)[k % 3]
        qpos = base.init_qpos + scale * rng.standard_normal(base.model.nq)
        qvel = base.init_qvel + 8 * scale * rng.standard_normal(base.model.nv)
        yield qpos, qvel


@pytest.mark.parametrize("env_id, kwargs", MUJOCO)
def test_batched_step_is_gymnasiums_step_on_random_states(env_id, kwargs):
    """Obs, reward (float64, ==), terminated, and the whole MuJoCo state after the step equal the installed
    gymnasium's ``step`` from the same state and action, over 3 consecutive steps from 48 random states; the
    unwrapped env's ``truncated`` is False (the TimeLimit wrapper truncates), as the batched step assumes."""
    env = gym.make(env_id, **kwargs)
    base, model = env.unwrapped, env.unwrapped.model
    rng = np.random.default_rng(zlib.crc32(repr((env_id, kwargs)).encode()))
    n, d = 48, env.action_space.shape[0]
    datas = [mujoco.MjData(model) for _ in range(n)]
    for data, (qpos, qvel) in zip(datas, _random_states(env, rng, n)):
        base.set_state(qpos, qvel)
        mujoco.mj_copyData(data, model, base.data)
    step = mujoco_batch.batch_stepper(env, mujoco_batch.views_for(datas))
    assert step is not None
    seen = {"terminated": 0, "clipped": 0}
    idx = rng.permutation(n)[: n - 5]  # a subset, out of order: indices select the copies
    for _k in range(3):
        actions = rng.uniform(-1.5, 1.5, (idx.size, d)).astype(env.action_space.dtype)
        before = [mujoco.MjData(model) for _ in idx]
        for copy, i in zip(before, idx):
            mujoco.mj_copyData(copy, model, datas[i])
        obs, rewards, terminated = step(idx, actions)
        assert obs.dtype == np.float64 and rewards.dtype == np.float64 and terminated.dtype == bool
        for c, i in enumerate(idx):
            mujoco.mj_copyData(base.data, model, before[c])
            o, r, term, trunc, _info = base.step(actions[c])
            assert np.array_equal(obs[c], o) and o.dtype == obs.dtype, (env_id, i)
            assert np.float64(r).tobytes() == rewards[c].tobytes(), (env_id, i, r, rewards[c])
            assert bool(term) == bool(terminated[c]) and trunc is False
            assert np.array_equal(_state(model, datas[i]), _state(model, base.data))  # the copy stepped alike
            seen["terminated"] += bool(term)
            seen["clipped"] += bool(np.any(np.abs(base.data.qvel) > 10))
    if env_id != "HalfCheetah-v5":
        assert seen["clipped"] > 0  # the velocity clip is exercised
    if env_id != "HalfCheetah-v5" and base._terminate_when_unhealthy:
        assert 0 < seen["terminated"] < 3 * idx.size  # healthy and unhealthy states both
    env.close()


@pytest.mark.parametrize("kind, cls", [("hopper", "gymnasium.envs.mujoco.hopper_v5.HopperEnv"),
                                       ("walker", "gymnasium.envs.mujoco.walker2d_v5.Walker2dEnv"),
                                       ("cheetah", "gymnasium.envs.mujoco.half_cheetah_v5.HalfCheetahEnv")])
def test_installed_gymnasium_is_the_source_the_batched_step_mirrors(kind, cls):
    """Fails when gymnasium's code for these envs changes: re-check ``mujoco_batch`` against the new source (the
    test above must pass), then record the new fingerprints in ``MIRRORED_SOURCE``. Until then the batched step
    is off (the env's own step runs; see the next test)."""
    import importlib

    module, name = cls.rsplit(".", 1)
    found = mujoco_batch.mirrored_source_sha256(getattr(importlib.import_module(module), name), kind)
    assert found == mujoco_batch.MIRRORED_SOURCE[kind], (
        f"gymnasium {gym.__version__}'s {name} is not the source mujoco_batch mirrors "
        f"(checked: gymnasium {mujoco_batch.GYMNASIUM_CHECKED})")


def test_another_gymnasium_source_turns_the_batched_step_off(monkeypatch):
    env = gym.make("Hopper-v5")
    env.reset(seed=0)
    views = mujoco_batch.views_for([mujoco.MjData(env.unwrapped.model)])
    monkeypatch.setattr(mujoco_batch, "_VERIFIED", {})
    monkeypatch.setitem(mujoco_batch.MIRRORED_SOURCE, "hopper", "0" * 64)
    with pytest.warns(RuntimeWarning, match="own step is used instead"):
        assert mujoco_batch.batch_stepper(env, views) is None
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # decided once: no second warning
        assert mujoco_batch.batch_stepper(env, views) is None

    def unreadable(_fn):
        raise OSError("could not get source code")

    monkeypatch.setattr(mujoco_batch, "_VERIFIED", {})
    monkeypatch.setattr(mujoco_batch.inspect, "getsource", unreadable)
    with pytest.warns(RuntimeWarning, match="cannot be read"):
        assert mujoco_batch.batch_stepper(env, views) is None
    env.close()


def test_an_override_of_a_mirrored_method_changes_the_fingerprint():
    from gymnasium.envs.mujoco.hopper_v5 import HopperEnv

    class Tweaked(HopperEnv):
        def control_cost(self, action):
            return 2 * super().control_cost(action)

    assert mujoco_batch.mirrored_source_sha256(Tweaked, "hopper") != mujoco_batch.MIRRORED_SOURCE["hopper"]


# -- fast_mlp against SB3 ----------------------------------------------------------------------------------------
ACTIVATIONS = ["Tanh", "ReLU", "ELU", "LeakyReLU", "SiLU"]


def _model(algo, activation, seed=0):
    """An SB3 actor-critic on LunarLander (8 observations, 2 actions) with random weights of order 1 (SB3's
    initial action head has gain 0.01, which would make every output tiny)."""
    from stable_baselines3 import A2C, PPO

    env = gym.make("LunarLanderContinuous-v3")
    cls = {"ppo": PPO, "a2c": A2C}[algo]
    model = cls("MlpPolicy", env, seed=seed, device="cpu",
                policy_kwargs={"net_arch": {"pi": [32, 16], "vf": [8]}, "activation_fn": getattr(nn, activation)})
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in model.policy.parameters():
            p.copy_(torch.randn(p.shape, generator=gen) * 0.4)
    env.close()
    return model


def _observations(n=64, dim=8, seed=1):
    rng = np.random.default_rng(seed)
    return (rng.standard_normal((n, dim)) * rng.choice([0.1, 1.0, 5.0], (n, 1))).astype(np.float32)


@pytest.mark.parametrize("activation", ACTIVATIONS)
@pytest.mark.parametrize("algo", ["ppo", "a2c"])
def test_numpy_actor_is_sb3s_forward(algo, activation):
    """Against SB3's public calls in float32 (``predict``, ``get_distribution(...).mode()``): within 1e-5 of the
    outputs' scale, as float32 rounding (6e-8 per operation, over sums of 32 terms and three layers) allows and
    nothing structural would. Against SB3's own forward run in float64: within 1e-12, the only difference being
    the summation order of the matrix products."""
    model = _model(algo, activation)
    policy = model.policy
    fast = fast_mlp.numpy_actor(policy)
    assert fast is not None
    obs = _observations()
    got = fast(obs)
    with torch.no_grad():
        mode = policy.get_distribution(torch.as_tensor(obs)).mode().numpy().astype(np.float64)
    scale = 1.0 + np.abs(mode).max()
    assert np.abs(mode).max() > 0.5  # outputs of order 1: the comparison means something
    np.testing.assert_allclose(got, mode, rtol=0, atol=1e-5 * scale)
    predicted, _ = model.predict(obs, deterministic=True)  # SB3 clips to the action space
    space = model.action_space
    np.testing.assert_allclose(np.clip(got, space.low, space.high), predicted, rtol=0, atol=1e-5 * scale)
    np.testing.assert_allclose(got, fast_mlp.sb3_forward64(policy, obs), rtol=0, atol=1e-12 * scale)


def test_victim_params_are_sb3s_distribution(tiny_models):
    """The victim's (mean, std) from the numpy actor: SB3's ``get_distribution`` mean (float32 tolerance, as
    above) and its stddev (exp of ``log_std`` in float64 against float32: 1e-6 relative)."""
    from robust_rl.agents.victims import GaussianPolicyVictim

    model = _model("ppo", "Tanh", seed=3)
    victim = GaussianPolicyVictim(model, algo="ppo")
    assert victim._fast is not None
    obs = _observations(seed=4)
    mean, std = victim.params(obs)
    with torch.no_grad():
        dist = model.policy.get_distribution(torch.as_tensor(obs)).distribution
    np.testing.assert_allclose(mean, dist.mean.numpy(), rtol=0, atol=1e-5 * (1 + np.abs(mean).max()))
    np.testing.assert_allclose(std, dist.stddev.numpy(), rtol=1e-6)


def test_a_changed_sb3_forward_turns_the_numpy_actor_off(monkeypatch):
    """If SB3 composed the actor differently (here: its ``forward_actor`` scaled), the check finds it, warns, and
    the victim runs SB3's torch forward."""
    from stable_baselines3.common.torch_layers import MlpExtractor

    from robust_rl.agents.victims import GaussianPolicyVictim

    model = _model("ppo", "ReLU")
    assert fast_mlp.numpy_actor(model.policy) is not None
    monkeypatch.setattr(MlpExtractor, "forward_actor", lambda self, features: self.policy_net(features) * 1.001)
    with pytest.warns(RuntimeWarning, match="does not reproduce"):
        assert fast_mlp.numpy_actor(model.policy) is None
    assert fast_mlp.numpy_actor(model.policy, check=False) is not None  # the structure alone looks the same
    with pytest.warns(RuntimeWarning, match="does not reproduce"):
        victim = GaussianPolicyVictim(model, algo="ppo")
    assert victim._fast is None
    obs = _observations(4)
    with torch.no_grad():
        want = model.policy.get_distribution(torch.as_tensor(obs)).mode().numpy()
    np.testing.assert_array_equal(victim.params(obs)[0], want.astype(np.float64))


def test_policies_the_numpy_actor_does_not_cover_get_none():
    from stable_baselines3 import PPO, SAC, TD3

    env = gym.make("Pendulum-v1")
    for model in (SAC("MlpPolicy", env, seed=0, device="cpu", policy_kwargs={"net_arch": [8]}),
                  TD3("MlpPolicy", env, seed=0, device="cpu", policy_kwargs={"net_arch": [8]}),
                  PPO("MlpPolicy", env, seed=0, device="cpu", use_sde=True, policy_kwargs={"net_arch": [8]}),
                  PPO("MlpPolicy", env, seed=0, device="cpu", policy_kwargs={"net_arch": [8],
                                                                          "activation_fn": nn.Softsign})):
        assert fast_mlp.numpy_actor(model.policy) is None
    env.close()


# -- gradients: the one-row descent without exec -----------------------------------------------------------------
# Digests of the outputs of the code before (its per-d source text compiled with exec), recorded on it. Only the
# log-density cases are hard-coded: they use + − × ÷ and sqrt alone (correctly rounded IEEE operations, the same
# bits on every machine); the density's exp and the random start's power are numpy's, whose last bit may depend
# on the CPU, so those are checked against the array loop in the same process instead.
ROW_DIGEST_LOG_DENSITY = "0de9f5ae5e1eb01a597f0b79ab638b4ca3873e497b5d3845afb4831ebe43df6d"
MAS_DIGEST_LOG_DENSITY = "72b5d932023320c0a08b6d7dbebcb660999c2c8fd3cc99c15fcfa475c40d5ec6"


def _row_cases(density):
    rng = np.random.default_rng(20240 + density)
    for d in range(1, 8):
        for k in range(12):
            mu = rng.standard_normal(d).tolist()
            sig = np.exp(rng.uniform(-3, 1, d))
            iv = (1.0 / (sig * sig)).tolist()
            c = float(-np.log(sig).sum() - 0.5 * d * np.log(2 * np.pi)) if density else 0.0
            x = (np.array(mu) + rng.uniform(0, 3) * rng.standard_normal(d) * sig).tolist()
            tol, steps, eta = [(1e-4, 25, 3.0), (0.0, 5, 0.5), (1e3, 3, 3.0), (1e-6, 40, 0.05)][k % 4]
            ball = None
            if k % 3 == 1:
                ball = (rng.standard_normal(d).tolist(), float(rng.uniform(0, 2)), float(rng.random() ** (1.0 / d)))
            yield (mu, iv, c, density), x, {"steps": steps, "step_size": eta, "tol": tol, "ball": ball}


def _row_digest(density):
    h = hashlib.sha256()
    for terms, x, kw in _row_cases(density):
        try:
            out, it = gradients.gaussian_descend_row(terms, x, **kw)
            h.update(struct.pack(f"<{len(out)}d", *out) + struct.pack("<q", it))
        except ValueError:
            h.update(b"nonfinite")
    return h.hexdigest()


class _StubVictim:
    """μ(s) = s W, σ fixed: the ``GaussianGrad`` that ``GaussianPolicyVictim.grad_fn`` builds (``rows=False``:
    the same gradient without its one-row terms, so MAS takes the array loop)."""

    def __init__(self, d, density, rng, rows=True):
        self.W, self.std = rng.standard_normal((3, d)), np.exp(rng.uniform(-2.5, 0.0, d))
        self.density, self.rows = density, rows

    def grad_fn(self, obs, params=None):
        mean = np.asarray(obs, dtype=np.float64) @ self.W
        std = np.broadcast_to(self.std, mean.shape).copy()
        inv_var = 1.0 / (std * std)
        const = -np.log(std).sum(-1) - 0.5 * mean.shape[-1] * np.log(2 * np.pi) if self.density else 0.0
        rows = GaussianGrad.row_constants(inv_var, const, self.density) if self.rows else None
        return GaussianGrad(mean, inv_var, const, rows, self.density)


def _mas_outputs(density, random_start, rows=True):
    rng = np.random.default_rng(7 + 2 * density + random_start)
    for d in range(1, 8):
        victim = _StubVictim(d, density, rng)
        victim.rows = rows
        for opts in ({}, {"tol": 0.0, "steps": 6}, {"step_size": 0.05, "steps": 40}):
            attack = MAS(budget=0.6, seed=3, random_start=random_start, **opts)
            attack.reset(1, Box(-1.0, 1.0, (d,)))
            for _t in range(10):
                obs = rng.standard_normal((1, 3)) * 0.5
                yield attack.perturb(victim, obs, np.clip(obs @ victim.W, -1, 1)), attack.last_iterations


def _mas_digest(density, random_start):
    h = hashlib.sha256()
    for delta, it in _mas_outputs(density, random_start):
        h.update(np.ascontiguousarray(delta, dtype="<f8").tobytes() + int(it).to_bytes(4, "little"))
    return h.hexdigest()


def test_row_descent_reproduces_the_recorded_digests():
    assert _row_digest(False) == ROW_DIGEST_LOG_DENSITY
    assert _mas_digest(False, False) == MAS_DIGEST_LOG_DENSITY


def _same(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b, equal_nan=True) \
        and np.array_equal(np.signbit(a), np.signbit(b))


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@pytest.mark.parametrize("density", [False, True])
def test_row_descent_is_the_array_loop(density):
    """Every case of the digests, density included, against ``descend``'s numpy array loop (the same gradient
    without its row terms) from the same start: the same iterate bits, iteration counts and errors."""
    checked = 0
    for (mu, iv, c, dens), x, kw in _row_cases(density):
        mean, inv_var = np.array([mu]), np.array([iv])
        const = np.array([c]) if dens else 0.0
        grad = GaussianGrad(mean, inv_var, const, None, dens)  # rows=None: no row terms, the array loop
        start = np.array([x])
        ball = kw.pop("ball")
        if ball is not None:  # the start uniform_ball's arithmetic gives for these draws
            z, r, u = np.array([ball[0]]), ball[1], ball[2]
            norm = np.maximum(np.sqrt(np.add.reduce(z * z, axis=-1, keepdims=True)), 1e-300)
            start = start + r * (z / norm * u)
        try:
            want, want_it = gradients.descend(None, start, grad_np=grad, **kw)
        except ValueError:
            with pytest.raises(ValueError, match="non-finite"):
                gradients.gaussian_descend_row((mu, iv, c, dens), x, ball=ball, **kw)
            continue
        got, it = gradients.gaussian_descend_row((mu, iv, c, dens), x, ball=ball, **kw)
        want = want - np.array([x]) if ball is not None else want
        assert _same(np.array([got]), want) and it == want_it, (len(mu), kw)
        checked += 1
    assert checked > 60


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@pytest.mark.parametrize("density", [False, True])
@pytest.mark.parametrize("random_start", [False, True])
def test_mas_one_row_path_is_its_array_path(density, random_start):
    for (fast, it_fast), (slow, it_slow) in zip(_mas_outputs(density, random_start),
                                                _mas_outputs(density, random_start, rows=False)):
        assert _same(fast, slow) and it_fast == it_slow


def test_the_descent_builds_no_code_at_run_time():
    import inspect

    source = inspect.getsource(gradients)
    assert "exec(" not in source and "compile(" not in source and not hasattr(gradients, "_ROW_DESCENTS")


# -- virtual: the single env's look-ahead path ------------------------------------------------------------------
class _Hybrid:
    """The attributes of a hybrid env layer that the path rule reads."""

    def __init__(self, t, switch_at=100, shadow=None, remote=None):
        self.elapsed_steps, self.switch_at, self._shadow, self._remote = t, switch_at, shadow, remote


def test_single_env_lookahead_path_is_a_rule_on_the_step_count(monkeypatch):
    sims = virtual.EnvListSims.__new__(virtual.EnvListSims)
    assert not hasattr(virtual, "_COSTS") and not hasattr(sims, "_costs")  # no timings kept anywhere
    monkeypatch.setattr(virtual, "SINGLE_SERVED_FROM", None)
    for _repeat in range(2):  # the same answers every time: nothing is learnt from earlier calls
        assert [sims._serve_single(_Hybrid(t)) for t in (0, 50, 99, 100, 400)] == [False] * 3 + [True] * 2
        assert sims._serve_single(_Hybrid(99), ahead=1) and not sims._serve_single(_Hybrid(98), ahead=1)
        assert sims._serve_single(_Hybrid(3, shadow=object())) and sims._serve_single(_Hybrid(3, remote=object()))
    monkeypatch.setattr(virtual, "SINGLE_SERVED_FROM", 10)
    assert [sims._serve_single(_Hybrid(t)) for t in (0, 9, 10, 11)] == [False, False, True, True]
