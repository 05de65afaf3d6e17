"""Safe loading of untrusted submissions: same victims as load_agent, hostile files run no code, caps hold."""

from __future__ import annotations

import base64
import io
import json
import pickle
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

from robust_rl.agents import load_agent
from robust_rl.security.safe_load import load_untrusted
from robust_rl.security.safe_stats import CONVERT_WARNING, convert_stats, read_obs_stats
from robust_rl.security.safe_zip import ZipLimits, read_members

ZOO = Path(__file__).resolve().parents[1] / "robust_rl" / "agents" / "zoo"
ZOO_AGENTS = sorted(p.name for p in ZOO.iterdir() if (p / "model.zip").is_file())
HOPPER = ZOO / "ppo-Hopper-v5"
LUNAR_DDQN = ZOO / "ddqn-LunarLanderContinuous-v3"


class Payload:
    """Unpickling this writes ``marker``: what a hostile file would do."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return (exec, (f"open({self.marker!r}, 'w').write('pwned')",))


def one_line_error(fn, *args, match: str | None = None, **kwargs) -> str:
    with pytest.raises(ValueError, match=match) as info:
        fn(*args, **kwargs)
    msg = str(info.value)
    assert msg and "\n" not in msg, msg
    return msg


def members_of(path: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(path) as z:
        return {n: z.read(n) for n in z.namelist()}


def write_zip(path: Path, members: dict[str, bytes], method=zipfile.ZIP_STORED) -> Path:
    with zipfile.ZipFile(path, "w", compression=method) as z:
        for name, raw in members.items():
            z.writestr(name, raw)
    return path


def with_data(src: Path, out: Path, edit) -> Path:
    """A copy of the model zip ``src`` whose ``data`` JSON went through ``edit(data)``."""
    members = members_of(src)
    data = json.loads(members["data"])
    edit(data)
    members["data"] = json.dumps(data).encode()
    return write_zip(out, members)


def observations(victim, n: int = 64, seed: int = 0) -> np.ndarray:
    space = victim.observation_space
    obs = np.random.default_rng(seed).normal(size=(n, *space.shape)) * 2.0
    return np.clip(obs, space.low, space.high).astype(space.dtype)


def assert_same_victim(ref, victim, n: int = 64) -> None:
    assert type(victim) is type(ref) and victim.algo == ref.algo
    obs = observations(ref, n)
    np.testing.assert_allclose(victim.act(obs), ref.act(obs), rtol=0, atol=1e-6)
    actions = torch.as_tensor(np.random.default_rng(1).uniform(ref.action_space.low, ref.action_space.high,
                                                                 size=(n, ref.action_dim)))
    np.testing.assert_allclose(victim.surrogate(obs, actions).detach().numpy(),
                               ref.surrogate(obs, actions).detach().numpy(), rtol=1e-9, atol=1e-12)


# -- the same victims as load_agent ----------------------------------------------------------------------
@pytest.mark.parametrize("name", ZOO_AGENTS)
def test_zoo_agent_safe_loaded_acts_like_load_agent(name, tmp_path, capsys):
    card = json.loads((ZOO / name / "card.json").read_text())
    stats = None
    if (ZOO / name / "vecnormalize.pkl").is_file():
        stats = convert_stats(ZOO / name / "vecnormalize.pkl", tmp_path / "stats.npz")
        assert CONVERT_WARNING.format(path=str(ZOO / name / "vecnormalize.pkl")) in capsys.readouterr().err
    ref = load_agent(f"zoo:{name}")
    assert (stats is None) == (ref.normalizer is None)
    victim = load_untrusted(ZOO / name / "model.zip", env_id=card["env_id"], algo=card["algo"], obs_norm=stats)
    ref_state, state = ref.policy.state_dict(), victim.policy.state_dict()
    assert list(state) == list(ref_state) and all(torch.equal(state[k], ref_state[k]) for k in state)
    if stats is not None:
        np.testing.assert_array_equal(victim.normalizer.mean, ref.normalizer.mean)
        np.testing.assert_array_equal(victim.normalizer.std, ref.normalizer.std)
        assert victim.normalizer.clip_obs == ref.normalizer.clip_obs
    assert_same_victim(ref, victim)


@pytest.mark.parametrize("algo, kwargs", [("a2c", {}), ("sac", {}), ("td3", {}), ("ddpg", {}),
                                          ("ppo", {"use_sde": True}), ("sac", {"use_sde": True})])
def test_other_algorithms_safe_loaded_act_like_load_agent(algo, kwargs, tiny_models):
    path = tiny_models(algo, "Pendulum-v1", **kwargs)
    victim = load_untrusted(path, env_id="Pendulum-v1", algo=algo)
    if algo in ("a2c", "ppo", "sac"):  # gSDE's state-dependent noise built from the plain use_sde
        assert getattr(victim.policy, "actor", victim.policy).use_sde == kwargs.get("use_sde", False)
    assert_same_victim(load_agent(path, algo), victim)


def test_defaults_when_policy_kwargs_are_absent(tmp_path):
    """ppo-LunarLander was saved with policy_kwargs {}: the default net_arch (64, 64) and tanh are ours."""
    victim = load_untrusted(ZOO / "ppo-LunarLanderContinuous-v3" / "model.zip", env_id="LunarLanderContinuous-v3",
                            algo="ppo")
    assert [m.out_features for m in victim.policy.mlp_extractor.policy_net if hasattr(m, "out_features")] == [64, 64]
    assert isinstance(victim.policy.mlp_extractor.policy_net[1], torch.nn.Tanh)


# -- hostile files run no code ---------------------------------------------------------------------------
def test_cloudpickle_payload_in_data_runs_no_code(tmp_path):
    marker = tmp_path / "pwned"
    payload = base64.b64encode(pickle.dumps(Payload(marker))).decode()

    def poison(data):
        for value in data.values():
            if isinstance(value, dict) and ":serialized:" in value:
                value[":serialized:"] = payload

    hostile = with_data(HOPPER / "model.zip", tmp_path / "model.zip", poison)
    stats = convert_stats(HOPPER / "vecnormalize.pkl", tmp_path / "stats.npz")
    victim = load_untrusted(hostile, env_id="Hopper-v5", algo="ppo", obs_norm=stats)
    assert not marker.exists()
    assert_same_victim(load_agent("zoo:ppo-Hopper-v5"), victim, n=16)  # the plain parts were enough
    # control: SB3's own loader (json_to_data, what PPO.load calls) runs the payload
    from stable_baselines3.common.save_util import json_to_data

    json_to_data(members_of(hostile)["data"].decode())
    assert marker.read_text() == "pwned"


@pytest.mark.filterwarnings("ignore:Detected pickle protocol")
@pytest.mark.parametrize("how", ["torch.save", "pickle"])
def test_pickle_payload_in_policy_pth_runs_no_code(how, tmp_path):
    marker = tmp_path / "pwned"
    buf = io.BytesIO()
    if how == "torch.save":
        torch.save({"mlp_extractor.policy_net.0.weight": Payload(marker)}, buf)
    else:
        pickle.dump(Payload(marker), buf)
    members = members_of(HOPPER / "model.zip")
    members["policy.pth"] = buf.getvalue()
    hostile = write_zip(tmp_path / "model.zip", members)
    msg = one_line_error(load_untrusted, hostile, env_id="Hopper-v5", algo="ppo", match="weights_only")
    assert "never unpickled" in msg and not marker.exists()
    # control: an unsafe load of the same bytes runs the payload
    if how == "torch.save":
        torch.load(io.BytesIO(members["policy.pth"]), weights_only=False)
    else:
        pickle.loads(members["policy.pth"])
    assert marker.read_text() == "pwned"


def test_stats_pickle_with_payload_runs_no_code(tmp_path):
    marker = tmp_path / "pwned"
    stats = tmp_path / "vecnormalize.pkl"
    stats.write_bytes(pickle.dumps(Payload(marker)))
    one_line_error(load_untrusted, HOPPER / "model.zip", env_id="Hopper-v5", algo="ppo", obs_norm=stats,
                   match="never unpickled.*convert-stats")
    renamed = stats.rename(tmp_path / "stats.npz")  # the suffix does not matter: the content is checked
    one_line_error(read_obs_stats, renamed, match="pickle")
    assert not marker.exists()
    pickle.loads(renamed.read_bytes())  # control
    assert marker.read_text() == "pwned"


def test_npz_object_array_with_payload_runs_no_code(tmp_path):
    marker = tmp_path / "pwned"
    path = tmp_path / "stats.npz"
    np.savez(path, mean=np.array([Payload(marker)], dtype=object), var=np.ones(11), clip_obs=10.0, epsilon=1e-8)
    one_line_error(load_untrusted, HOPPER / "model.zip", env_id="Hopper-v5", algo="ppo", obs_norm=path,
                   match="without unpickling")
    assert not marker.exists()
    np.load(path, allow_pickle=True)["mean"]  # control
    assert marker.read_text() == "pwned"


def test_convert_stats_unpickles_and_says_so(tmp_path, capsys):
    marker = tmp_path / "pwned"
    own = tmp_path / "vecnormalize.pkl"
    own.write_bytes(pickle.dumps(Payload(marker)))
    one_line_error(convert_stats, own, match="does not hold VecNormalize")
    assert marker.exists() and "unpickles" in capsys.readouterr().err


# -- caps and malformed files: one line each ---------------------------------------------------------------
def test_zip_bomb_is_refused_before_inflating(tmp_path):
    members = members_of(HOPPER / "model.zip")
    bomb = tmp_path / "bomb.zip"
    with zipfile.ZipFile(bomb, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for name, raw in members.items():
            z.writestr(name, raw)
        with z.open("padding", "w") as fh:  # 64 MiB of zeros: about 64 KiB on disk
            block = bytes(1 << 20)
            for _ in range(64):
                fh.write(block)
    assert bomb.stat().st_size < 4 << 20
    one_line_error(load_untrusted, bomb, env_id="Hopper-v5", algo="ppo",
                   match=r"compression ratio \d+, over the cap of 100 \(zip bomb")
    small = ZipLimits(max_member_bytes=1 << 20, max_ratio=1e9)
    one_line_error(load_untrusted, bomb, env_id="Hopper-v5", algo="ppo", limits=small, match="over the 1.0 MiB cap")
    one_line_error(read_members, bomb, ("data",), limits=ZipLimits(max_total_bytes=8 << 20, max_ratio=1e9),
                   match="in all")
    many = write_zip(tmp_path / "many.zip", {f"m{i}": b"" for i in range(100)})
    one_line_error(read_members, many, ("data",), match="100 members")


def test_forged_header_cannot_inflate_past_its_declared_size(tmp_path):
    path = write_zip(tmp_path / "forged.zip", {"data": b"{}" + b" " * (1 << 16), "policy.pth": b"x"},
                     method=zipfile.ZIP_DEFLATED)
    raw = bytearray(path.read_bytes())
    declared = (1 << 16) + 2
    for sig, offset in ((b"PK\x03\x04", 22), (b"PK\x01\x02", 24)):  # local header and central directory sizes
        at = raw.find(sig)
        assert int.from_bytes(raw[at + offset:at + offset + 4], "little") == declared
        raw[at + offset:at + offset + 4] = (100).to_bytes(4, "little")
    path.write_bytes(bytes(raw))
    one_line_error(read_members, path, ("data",), match="not a valid zip|declared")


def test_truncated_and_non_zip_files(tmp_path):
    raw = (HOPPER / "model.zip").read_bytes()
    (tmp_path / "half.zip").write_bytes(raw[: len(raw) // 2])
    one_line_error(load_untrusted, tmp_path / "half.zip", env_id="Hopper-v5", algo="ppo", match="truncated")
    (tmp_path / "text.zip").write_text("not a zip")
    one_line_error(load_untrusted, tmp_path / "text.zip", env_id="Hopper-v5", algo="ppo", match="not a valid zip")
    one_line_error(load_untrusted, tmp_path / "absent.zip", env_id="Hopper-v5", algo="ppo", match="not found")


@pytest.mark.parametrize("missing", ["data", "policy.pth"])
def test_missing_members(missing, tmp_path):
    members = members_of(HOPPER / "model.zip")
    del members[missing]
    path = write_zip(tmp_path / "model.zip", members)
    one_line_error(load_untrusted, path, env_id="Hopper-v5", algo="ppo", match=f"no '{missing}' member")


def test_data_that_is_not_plain_json(tmp_path):
    members = members_of(HOPPER / "model.zip")
    members["data"] = pickle.dumps({"policy_kwargs": {}})
    path = write_zip(tmp_path / "model.zip", members)
    one_line_error(load_untrusted, path, env_id="Hopper-v5", algo="ppo", match="not plain JSON")


def test_wrong_shapes(tmp_path):
    small_arch = with_data(HOPPER / "model.zip", tmp_path / "a.zip",
                           lambda d: d["policy_kwargs"].update(net_arch={"pi": [64, 64], "vf": [64, 64]}))
    one_line_error(load_untrusted, small_arch, env_id="Hopper-v5", algo="ppo", match="do not fit.*shape")
    one_line_error(load_untrusted, HOPPER / "model.zip", env_id="Walker2d-v5", algo="ppo",
                   match=r"shape \(11,\) but Walker2d-v5 has \(17,\)")
    members = members_of(HOPPER / "model.zip")
    state = torch.load(io.BytesIO(members["policy.pth"]), weights_only=True)
    state["action_net.weight"] = state["action_net.weight"][:2]
    buf = io.BytesIO()
    torch.save(state, buf)
    members["policy.pth"] = buf.getvalue()
    path = write_zip(tmp_path / "b.zip", members)
    one_line_error(load_untrusted, path, env_id="Hopper-v5", algo="ppo", match=r"action_net.weight \(2, 256\)")


def test_huge_net_arch_is_refused_before_building(tmp_path):
    path = with_data(HOPPER / "model.zip", tmp_path / "huge.zip",
                     lambda d: d["policy_kwargs"].update(net_arch=[8192] * 16))
    one_line_error(load_untrusted, path, env_id="Hopper-v5", algo="ppo", match="need at least .* weights")
    path = with_data(HOPPER / "model.zip", tmp_path / "wide.zip",
                     lambda d: d["policy_kwargs"].update(net_arch=[10 ** 9]))
    one_line_error(load_untrusted, path, env_id="Hopper-v5", algo="ppo", match="layer sizes")


@pytest.mark.parametrize("activation", ["<class 'torch.nn.modules.activation.Hardswish'>",
                                        "<class 'evil.Backdoor'>", "os.system", ["relu"], {"a": 1}])
def test_unknown_activation_is_refused(activation, tmp_path):
    path = with_data(HOPPER / "model.zip", tmp_path / "model.zip",
                     lambda d: d["policy_kwargs"].update(activation_fn=activation))
    one_line_error(load_untrusted, path, env_id="Hopper-v5", algo="ppo", match="activation .* is not allowed")


def test_unsupported_policy_kwargs_and_algo_mismatch(tmp_path):
    path = with_data(HOPPER / "model.zip", tmp_path / "fe.zip", lambda d: d["policy_kwargs"].update(
        features_extractor_class="<class 'evil.Extractor'>"))
    one_line_error(load_untrusted, path, env_id="Hopper-v5", algo="ppo", match="features extractor")
    path = with_data(HOPPER / "model.zip", tmp_path / "key.zip", lambda d: d["policy_kwargs"].update(dropout=0.5))
    one_line_error(load_untrusted, path, env_id="Hopper-v5", algo="ppo", match="'dropout' is not supported")
    one_line_error(load_untrusted, LUNAR_DDQN / "model.zip", env_id="LunarLanderContinuous-v3", algo="ppo",
                   match="saved by ddqn.*--algo ddqn")
    one_line_error(load_untrusted, HOPPER / "model.zip", env_id="Hopper-v5", algo="dqn", match="unknown algorithm")


def test_nan_weights_are_refused(tmp_path):
    members = members_of(LUNAR_DDQN / "model.zip")
    state = torch.load(io.BytesIO(members["policy.pth"]), weights_only=True)
    next(iter(state.values()))[0] = float("nan")
    buf = io.BytesIO()
    torch.save(state, buf)
    members["policy.pth"] = buf.getvalue()
    path = write_zip(tmp_path / "model.zip", members)
    one_line_error(load_untrusted, path, env_id="LunarLanderContinuous-v3", algo="ddqn", match="NaN or inf")


def _stats(path: Path, **arrays) -> Path:
    base = {"mean": np.zeros(11), "var": np.ones(11), "clip_obs": 10.0, "epsilon": 1e-8}
    base.update(arrays)
    np.savez(path, **{k: v for k, v in base.items() if v is not None})
    return path


@pytest.mark.parametrize("arrays, match", [
    ({"mean": np.full(11, np.nan)}, "'mean' holds NaN"),
    ({"var": np.r_[np.ones(10), np.inf]}, "'var' holds NaN or inf"),
    ({"var": -np.ones(11)}, "negative"),
    ({"mean": np.zeros(8)}, r"shape \(8,\) but the env's observations have shape \(11,\)"),
    ({"clip_obs": np.ones(2)}, "must be a scalar"),
    ({"clip_obs": 0.0}, "clip_obs must be > 0"),
    ({"epsilon": None}, "lack epsilon"),
    ({"count": np.float64(3)}, "unknown arrays count"),
    ({"mean": np.array(["a"] * 11)}, "not a number"),
])
def test_bad_stats_are_refused(arrays, match, tmp_path):
    path = _stats(tmp_path / "stats.npz", **arrays)
    one_line_error(load_untrusted, HOPPER / "model.zip", env_id="Hopper-v5", algo="ppo", obs_norm=path, match=match)


def test_stats_header_declaring_more_than_it_holds(tmp_path):
    """np.load allocates the declared shape before reading: a 8 TB header over 8 bytes is refused first."""
    path = _stats(tmp_path / "stats.npz")
    members = members_of(path)
    fh = io.BytesIO()
    np.lib.format.write_array_header_1_0(fh, {"descr": "<f8", "fortran_order": False, "shape": (10 ** 12,)})
    members["mean.npy"] = fh.getvalue() + bytes(8)
    write_zip(path, members)
    one_line_error(read_obs_stats, path, match=r"declares shape \(1000000000000,\)")


def test_converted_stats_round_trip(tmp_path):
    out = convert_stats(HOPPER / "vecnormalize.pkl", tmp_path / "s.npz")
    with open(HOPPER / "vecnormalize.pkl", "rb") as fh:
        vn = pickle.load(fh)
    s = read_obs_stats(out, (11,))
    np.testing.assert_array_equal(s["mean"], vn.obs_rms.mean)
    np.testing.assert_array_equal(s["var"], vn.obs_rms.var)
    assert (s["clip_obs"], s["epsilon"]) == (vn.clip_obs, vn.epsilon)
    assert s["reward_std"] == np.sqrt(vn.ret_rms.var + vn.epsilon)  # norm_reward=True: the critic's units
    with np.load(out, allow_pickle=False) as z:
        assert sorted(z.files) == ["clip_obs", "epsilon", "mean", "reward_std", "var"]


def test_untrusted_critic_units_match_the_trusted_loader(tmp_path):
    """The planning attack's critic bootstrap reads gamma and the reward scale; from a zip + converted stats
    they must equal what load_agent (which unpickles) gives, so plan scores the same on both paths."""
    from robust_rl.agents import load_agent
    from robust_rl.attacks.plan import _critic, _reward_scale

    stats = convert_stats(HOPPER / "vecnormalize.pkl", tmp_path / "s.npz")
    safe = load_untrusted(HOPPER / "model.zip", env_id="Hopper-v5", algo="ppo", obs_norm=stats)
    trusted = load_agent("zoo:ppo-Hopper-v5")
    assert _reward_scale(safe) == _reward_scale(trusted) > 50  # ~124: VecNormalize's return std
    obs = np.random.default_rng(0).standard_normal((4, 11)) * 0.1
    (v_safe, g_safe), (v_trusted, g_trusted) = _critic(safe, None, None), _critic(trusted, None, None)
    assert g_safe == g_trusted == trusted.model.gamma
    np.testing.assert_allclose(v_safe(obs), v_trusted(obs), rtol=1e-12)
    # without reward_std (a hand-made npz of rewards never normalised) the raw value net is read
    z = dict(np.load(stats))
    z.pop("reward_std")
    np.savez(tmp_path / "plain.npz", **z)
    plain = load_untrusted(HOPPER / "model.zip", env_id="Hopper-v5", algo="ppo", obs_norm=tmp_path / "plain.npz")
    assert _reward_scale(plain) == 1.0


def test_stats_reward_std_must_be_a_positive_scalar(tmp_path):
    base = {"mean": np.zeros(11), "var": np.ones(11), "clip_obs": np.float64(10), "epsilon": np.float64(1e-8)}
    for bad, match in ((np.float64(-1.0), "reward_std must be > 0"), (np.ones(2), "'reward_std' must be a scalar"),
                       (np.float64(np.nan), "NaN")):
        np.savez(tmp_path / "bad.npz", **base, reward_std=bad)
        one_line_error(read_obs_stats, tmp_path / "bad.npz", match=match)


def test_untrusted_zip_gamma_is_read_and_checked(tmp_path):
    """gamma comes from the zip's plain data (HalfCheetah's zoo PPO uses 0.98, not the 0.99 default)."""
    cheetah = ZOO / "ppo-HalfCheetah-v5" / "model.zip"
    v = load_untrusted(cheetah, env_id="HalfCheetah-v5", algo="ppo")
    assert v.model.gamma == 0.98
    bad = tmp_path / "bad.zip"
    with zipfile.ZipFile(cheetah) as src, zipfile.ZipFile(bad, "w") as dst:
        for info in src.infolist():
            raw = src.read(info.filename)
            if info.filename == "data":
                data = json.loads(raw)
                data["gamma"] = "0.99; import os"
                raw = json.dumps(data).encode()
            dst.writestr(info.filename, raw)
    one_line_error(load_untrusted, bad, env_id="HalfCheetah-v5", algo="ppo", match="data field 'gamma'")


def test_cli_convert_stats(tmp_path, capsys):
    from robust_rl.cli import main

    out = tmp_path / "stats.npz"
    assert main(["leaderboard", "convert-stats", str(HOPPER / "vecnormalize.pkl"), "--out", str(out)]) == 0
    assert "unpickles" in capsys.readouterr().err
    assert read_obs_stats(out, (11,))["clip_obs"] == 10.0
    (tmp_path / "junk.pkl").write_bytes(b"not a pickle")
    assert main(["leaderboard", "convert-stats", str(tmp_path / "junk.pkl")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("robust-rl: error: cannot unpickle") and len(err) == 2  # the warning, the error
