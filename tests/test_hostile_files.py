"""Hostile files: each is refused in one line, quickly and in little memory.

A deflate bomb inside ``policy.pth`` (torch's zip reader has no caps), YAML alias bombs and deep nesting in an
agent folder, numbers too large for a float, env_kwargs the env does not take or that change its time limit,
symlinks that leave the folder, and a zip holding ``policy.pth`` twice. The bombs are built here small (a few
MB) and are never inflated by the tests: the point is that the loaders refuse them before anything does."""

from __future__ import annotations

import io
import json
import os
import shutil
import struct
import subprocess
import sys
import textwrap
import warnings
import zipfile
import zlib
from pathlib import Path

import pytest
import yaml

from robust_rl.agents import load_agent
from robust_rl.agents.folders import MAX_FRAME_STACK, inspect_agent
from robust_rl.errors import UserError
from robust_rl.safe_yaml import safe_yaml_load
from robust_rl.security import safe_load as safe_load_module
from robust_rl.security.safe_load import WEIGHT_LIMITS, load_untrusted
from robust_rl.security.safe_zip import ZipLimits, read_members

ROOT = Path(__file__).resolve().parents[1]
ZOO = ROOT / "robust_rl" / "agents" / "zoo"
LUNAR = ZOO / "ppo-LunarLanderContinuous-v3" / "model.zip"
LUNAR_ENV = "LunarLanderContinuous-v3"
_MIB = 1 << 20


def one_line(fn, *args, match: str, **kwargs) -> str:
    """The message of the UserError ``fn`` raises: one short line matching ``match``."""
    with pytest.raises(UserError, match=match) as info:
        fn(*args, **kwargs)
    msg = str(info.value)
    assert msg and "\n" not in msg and len(msg) < 500, msg[:1000]
    return msg


# -- building hostile zips byte by byte (so their headers can say anything) ------------------------------------
def deflated_zeros(mib: int) -> bytes:
    """A raw deflate stream of ``mib`` MiB of zeros, ~1 KB per MiB, built without inflating it: one MiB of
    zeros compressed and fully flushed gives the same bytes every time, so they repeat."""
    comp = zlib.compressobj(9, zlib.DEFLATED, -15)
    first = comp.compress(bytes(_MIB)) + comp.flush(zlib.Z_FULL_FLUSH)
    block = comp.compress(bytes(_MIB)) + comp.flush(zlib.Z_FULL_FLUSH)
    assert block == first
    return block * mib + comp.flush()


def raw_zip(records) -> bytes:
    """A zip of ``(name, payload, declared uncompressed size, method, crc32)`` records written as given (the
    payload is already deflated for method 8), so the declared sizes can be anything."""
    out, central = io.BytesIO(), []
    for name, payload, usize, method, crc in records:
        offset, raw_name = out.tell(), name.encode()
        out.write(struct.pack("<4sHHHHHIIIHH", b"PK\x03\x04", 20, 0, method, 0, 0x21, crc, len(payload), usize,
                              len(raw_name), 0) + raw_name + payload)
        central.append(struct.pack("<4sHHHHHHIIIHHHHHII", b"PK\x01\x02", 20, 20, 0, method, 0, 0x21, crc,
                                   len(payload), usize, len(raw_name), 0, 0, 0, 0, 0, offset) + raw_name)
    start = out.tell()
    out.write(b"".join(central))
    out.write(struct.pack("<4sHHHHIIH", b"PK\x05\x06", 0, 0, min(len(central), 0xFFFF),
                          min(len(central), 0xFFFF), out.tell() - start, start, 0))
    return out.getvalue()


def stored_records(raw: bytes) -> list:
    with zipfile.ZipFile(io.BytesIO(raw)) as archive:
        return [(info.filename, archive.read(info), info.file_size, 0, info.CRC) for info in archive.infolist()]


def members(path: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(path) as archive:
        return {name: archive.read(name) for name in archive.namelist()}


def model_with_policy(out: Path, policy_pth: bytes, src: Path = LUNAR) -> Path:
    parts = {**members(src), "policy.pth": policy_pth}
    with zipfile.ZipFile(out, "w") as archive:
        for name, raw in parts.items():
            archive.writestr(name, raw)
    return out


def bomb_policy(mib: int, *, forged: bool = False) -> bytes:
    """LUNAR's policy.pth with its largest tensor record replaced by a deflate stream of ``mib`` MiB of zeros.
    ``forged``: the headers keep the record's true small size, so only inflating shows the bomb."""
    records = stored_records(members(LUNAR)["policy.pth"])
    big = max(range(len(records)), key=lambda i: len(records[i][1]) if "/data/" in records[i][0] else -1)
    name, payload, _size, _method, crc = records[big]
    records[big] = (name, deflated_zeros(mib), len(payload) if forged else mib * _MIB, 8, crc)
    return raw_zip(records)


@pytest.fixture(scope="module")
def bomb(tmp_path_factory) -> Path:
    """A 2.3 MB model whose policy.pth declares a 2 GiB tensor record (torch's reader took 2.3 GB for it)."""
    path = model_with_policy(tmp_path_factory.mktemp("bomb") / "model.zip", bomb_policy(2048))
    assert path.stat().st_size < 3 * _MIB
    return path


@pytest.fixture()
def no_torch_load(monkeypatch):
    """torch.load, as safe_load calls it, fails the test: the refusal must come before torch reads anything."""
    def refuse(*args, **kwargs):
        raise AssertionError("torch.load was reached with a hostile policy.pth")
    monkeypatch.setattr(safe_load_module.torch, "load", refuse)


# -- item 3: a zip bomb inside policy.pth ----------------------------------------------------------------------
def test_policy_pth_bomb_is_refused_before_torch_reads_it(bomb, no_torch_load):
    msg = one_line(load_untrusted, bomb, env_id=LUNAR_ENV, algo="ppo", match=r"'policy.pth': member 'archive/data/")
    assert "inflates to 2048.0 MiB, over the 256.0 MiB cap" in msg


def test_policy_pth_bomb_peak_memory_stays_small(bomb):
    """In a fresh interpreter: the refusal costs what importing torch costs (~250 MB), not the 2.3 GB torch's
    own reader allocated for this file."""
    code = textwrap.dedent(f"""
        import resource, sys
        from robust_rl.security.safe_load import load_untrusted
        try:
            load_untrusted({str(bomb)!r}, env_id={LUNAR_ENV!r}, algo="ppo")
        except ValueError as exc:
            print(type(exc).__name__, exc)
        print("maxrss_mib", resource.getrusage(resource.RUSAGE_SELF).ru_maxrss // 1024)
    """)
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=ROOT,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert run.returncode == 0, run.stderr[-2000:]
    peak = int(run.stdout.split("maxrss_mib")[1])
    assert peak < 1024, f"peak RSS {peak} MiB"
    assert run.stdout.startswith("UserError") and "over the 256.0 MiB cap" in run.stdout, run.stdout


def test_policy_pth_bomb_is_one_line_in_the_sandbox(bomb):
    from robust_rl.security.sandbox import SandboxError, probe_untrusted, run_limited

    with pytest.raises(SandboxError) as info:
        run_limited(probe_untrusted, str(bomb), kwargs={"env_id": LUNAR_ENV, "algo": "ppo"}, memory_mb=8192)
    msg = str(info.value)
    assert info.value.kind == "error" and "\n" not in msg, msg
    assert "over the 256.0 MiB cap" in msg and "RuntimeError" not in msg, msg


def test_policy_pth_ratio_forged_header_total_and_count_caps(tmp_path, no_torch_load):
    ratio = model_with_policy(tmp_path / "ratio.zip", bomb_policy(200))  # under the size caps
    one_line(load_untrusted, ratio, env_id=LUNAR_ENV, algo="ppo", match=r"compression ratio \d+, over the cap of 100")
    forged = model_with_policy(tmp_path / "forged.zip", bomb_policy(2048, forged=True))
    one_line(load_untrusted, forged, env_id=LUNAR_ENV, algo="ppo", match="'policy.pth'.*(CRC|declared)")
    records = stored_records(members(LUNAR)["policy.pth"])
    stream = deflated_zeros(100)
    three = records + [(f"archive/data/x{i}", stream, 100 * _MIB, 8, 0) for i in range(3)]
    total = model_with_policy(tmp_path / "total.zip", raw_zip(three))
    one_line(load_untrusted, total, env_id=LUNAR_ENV, algo="ppo", match=r"inflates to 3\d\d\.\d MiB in all",
             weight_limits=ZipLimits(max_members=1024, max_ratio=1e9, max_member_bytes=256 * _MIB,
                                     max_total_bytes=256 * _MIB))
    many = records + [(f"archive/extra/{i}", b"", 0, 0, 0) for i in range(WEIGHT_LIMITS.max_members)]
    count = model_with_policy(tmp_path / "count.zip", raw_zip(many))
    one_line(load_untrusted, count, env_id=LUNAR_ENV, algo="ppo", match=r"members, over the cap of 1024")


def test_a_huge_central_directory_is_refused_before_zipfile_parses_it(tmp_path, monkeypatch):
    """zipfile makes one ZipInfo per entry: 63 MB of directory cost it 640 MB and 13 s. The declared size is
    checked first, for the model zip and for policy.pth inside it."""
    entries = raw_zip([(f"e{i:07d}" + "x" * 40, b"", 0, 0, 0) for i in range(25_000)])  # 2.1 MB of directory
    parsed = []
    monkeypatch.setattr(zipfile.ZipFile, "_RealGetContents", lambda self: parsed.append(1))
    outer = tmp_path / "outer.zip"
    outer.write_bytes(entries)
    one_line(read_members, outer, ("data",), match=r"central directory of 2\.\d MiB, over the 1\.0 MiB cap")
    assert not parsed
    monkeypatch.undo()
    inner = model_with_policy(tmp_path / "inner.zip", entries)
    one_line(load_untrusted, inner, env_id=LUNAR_ENV, algo="ppo", match=r"'policy.pth' declares a central directory")


def test_a_clean_policy_pth_still_loads_bit_for_bit():
    import numpy as np
    import torch

    victim = load_untrusted(LUNAR, env_id=LUNAR_ENV, algo="ppo")
    reference = torch.load(io.BytesIO(members(LUNAR)["policy.pth"]), weights_only=True)
    state = victim.model.policy.state_dict()
    assert reference.keys() == state.keys()
    for key, tensor in reference.items():
        assert torch.equal(tensor, state[key]), key
    assert np.isfinite(victim.act(np.zeros((1, 8), dtype=np.float32))).all()


# -- item 7 (loader): numbers too large for a float --------------------------------------------------------------
def _with_data(src: Path, out: Path, edit) -> Path:
    parts = members(src)
    data = json.loads(parts["data"])
    edit(data)
    parts["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(out, "w") as archive:
        for name, raw in parts.items():
            archive.writestr(name, raw)
    return out


def test_a_400_digit_gamma_is_one_line(tmp_path):
    path = _with_data(LUNAR, tmp_path / "gamma.zip", lambda d: d.update(gamma=10 ** 400))
    msg = one_line(load_untrusted, path, env_id=LUNAR_ENV, algo="ppo", match="data field 'gamma' is 1000")
    assert "not a number (0, 1]" in msg


def test_a_400_digit_clip_mean_is_one_line(tiny_models, tmp_path):
    def edit(data):
        data["policy_kwargs"]["clip_mean"] = 10 ** 400

    path = _with_data(Path(tiny_models("sac", "Pendulum-v1")), tmp_path / "clip.zip", edit)
    one_line(load_untrusted, path, env_id="Pendulum-v1", algo="sac", match="clip_mean must be a finite number")


# -- item 6: YAML alias bombs, deep nesting, size -----------------------------------------------------------
def billion_laughs(levels: int = 9) -> str:
    """The billion-laughs pattern: ``levels`` anchors of 9 aliases each (9 levels: 342 bytes, 9^9 strings)."""
    names = "abcdefghi"[:levels]
    text = 'a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]\n'
    for prev, name in zip(names, names[1:]):
        text += f"{name}: &{name} [" + ",".join([f"*{prev}"] * 9) + "]\n"
    return text


def hub_folder(root: Path, *, config: str = "normalize: false\n", env_kwargs: str | None = None,
               model: Path = LUNAR) -> Path:
    """A Hub download of ppo-LunarLanderContinuous-v3 (the zoo's model) with the given config.yml."""
    folder = root / "ppo-LunarLanderContinuous-v3"
    folder.mkdir()
    shutil.copy(model, folder / "ppo-LunarLanderContinuous-v3.zip")
    (folder / "config.yml").write_text(config)
    if env_kwargs is not None:
        (folder / "env_kwargs.yml").write_text(env_kwargs)
    return folder


def test_the_358_byte_alias_bomb_is_refused_at_once(tmp_path):
    """Today's reader ran past 120 s at 2.1 GB on it (under normalize or frame_stack); in a child with 1.5 GB of
    address space and 60 s it must give one short line, for each key that reads a value."""
    assert len(billion_laughs()) < 400
    folders = []
    for key in ("normalize", "frame_stack", "env_wrapper"):
        root = tmp_path / key
        root.mkdir()
        folders.append(str(hub_folder(root, config=billion_laughs() + f"{key}: *i\n")))
    code = textwrap.dedent(f"""
        import resource, time
        resource.setrlimit(resource.RLIMIT_AS, (1536 << 20, 1536 << 20))
        from robust_rl.agents.folders import inspect_agent
        for folder in {folders!r}:
            start = time.monotonic()
            try:
                inspect_agent(folder)
                print("LOADED")
            except ValueError as exc:
                print(f"{{time.monotonic() - start:.2f}} {{exc}}")
    """)
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert run.returncode == 0, run.stderr[-2000:]
    lines = run.stdout.splitlines()
    assert len(lines) == 3, run.stdout[:2000]
    for line in lines:
        seconds, msg = line.split(" ", 1)
        assert float(seconds) < 5 and len(msg) < 400 and "alias bomb" in msg, line[:500]


@pytest.mark.parametrize("key", ["normalize", "frame_stack", "env_wrapper", "env_kwargs"])
def test_a_smaller_alias_bomb_gives_a_short_line_under_every_key(key, tmp_path):
    """9^6 strings: today's reader builds them and quotes them all (a 3-4 MB error line)."""
    folder = hub_folder(tmp_path, config=billion_laughs(6) + f"{key}: *f\n")
    one_line(inspect_agent, folder, match="alias")


@pytest.mark.parametrize("text,match", [
    ("[" * 5000 + "]" * 5000, "nests deeper than 32 levels"),
    ("".join("  " * i + f"k{i}:\n" for i in range(200)), "nests deeper than 32 levels"),
    ("a: &a [*a]\nnormalize: *a\n", "alias that contains itself"),
    ("n_envs: " + "9" * 5000 + "\n", "a value cannot be read"),
    ("policy: " + "x" * (300 << 10) + "\n", "over the 256 KiB cap"),
    ("!!python/object/apply:os.system ['echo pwned']\n", "only plain YAML"),
])
def test_deep_recursive_huge_or_tagged_yaml_is_one_line(text, match, tmp_path):
    folder = hub_folder(tmp_path, config=text)
    one_line(inspect_agent, folder, match=match)


def test_yaml_within_the_caps_still_reads_aliases_and_the_ordered_dict_tag(tmp_path):
    from collections import OrderedDict

    path = tmp_path / "config.yml"
    shared = ["x", "y"]
    with open(path, "w") as fh:  # yaml.dump writes an anchor for an object it meets twice
        yaml.dump(OrderedDict([("a", shared), ("b", shared), ("normalize", False)]), fh)
    assert "&id001" in path.read_text() and "OrderedDict" in path.read_text()
    assert safe_yaml_load(path) == {"a": ["x", "y"], "b": ["x", "y"], "normalize": False}


def test_a_long_value_is_quoted_only_as_a_short_prefix(tmp_path):
    folder = hub_folder(tmp_path, config="env_wrapper: " + "W" * 100_000 + "\n")
    msg = one_line(inspect_agent(folder).time_feature, match="names env wrapper 'WWW")
    assert msg.count("W") < 100


# -- item 7 (folders): env_kwargs, frame_stack ------------------------------------------------------------------
@pytest.mark.parametrize("env_kwargs,match", [
    ("foo: 1\n", r"env_kwargs key 'foo' .* is not an option of LunarLanderContinuous-v3 \(it takes .*gravity"),
    ("continuous: 'yes'\n", r"env_kwargs continuous = 'yes' .* is not a bool"),
    ("gravity: strong\n", r"env_kwargs gravity = 'strong' .* is not a float"),
    ("gravity: " + "9" * 400 + "\n", r"env_kwargs gravity = 9999.* is not a float"),
    ("[1, 2]\n", "is not a mapping"),
    ("1: 2\n", "is not a keyword name"),
])
def test_env_kwargs_the_env_does_not_take_are_one_line(env_kwargs, match, tmp_path):
    folder = hub_folder(tmp_path, env_kwargs=env_kwargs)
    one_line(inspect_agent, folder, match=match)
    one_line(load_agent, folder, match=match)


def test_env_kwargs_of_the_env_still_load(tmp_path):
    folder = hub_folder(tmp_path, env_kwargs="gravity: -9\nenable_wind: false\n")
    assert inspect_agent(folder).env_kwargs == {"gravity": -9, "enable_wind": False}


@pytest.mark.parametrize("value", [100_000_000, MAX_FRAME_STACK + 1, -1, "4"])
def test_frame_stack_out_of_range_is_one_line(value, tmp_path):
    folder = hub_folder(tmp_path, config=f"normalize: false\nframe_stack: {json.dumps(value)}\n")
    one_line(inspect_agent, folder, match=f"frame_stack .* must be an integer in 0..{MAX_FRAME_STACK}")


# -- item 9: symlinks, the time limit, a duplicate policy.pth ----------------------------------------------------
def test_a_symlink_out_of_the_folder_is_refused_without_quoting_its_target(tmp_path):
    secret = tmp_path / "secret.txt"
    secret.write_text("SECRET-CONTENTS-of-a-private-file\n")
    root = tmp_path / "download"
    root.mkdir()
    folder = hub_folder(root)
    (folder / "env_kwargs.yml").symlink_to(secret)
    msg = one_line(inspect_agent, folder, match="is a symlink that leaves the agent folder")
    assert "SECRET" not in msg and "env_kwargs.yml" in msg
    msg = one_line(load_agent, folder, match="symlink that leaves")
    assert "SECRET" not in msg


def test_symlinked_model_or_statistics_out_of_the_folder_are_refused(tmp_path):
    root = tmp_path / "download"
    root.mkdir()
    folder = hub_folder(root)
    outside = tmp_path / "elsewhere.zip"
    shutil.move(folder / "ppo-LunarLanderContinuous-v3.zip", outside)
    (folder / "ppo-LunarLanderContinuous-v3.zip").symlink_to(outside)
    one_line(inspect_agent, folder, match="ppo-LunarLanderContinuous-v3.zip' is a symlink that leaves")
    (folder / "ppo-LunarLanderContinuous-v3.zip").unlink()
    shutil.copy(LUNAR, folder / "ppo-LunarLanderContinuous-v3.zip")
    (folder / "vec_normalize.pkl").symlink_to(tmp_path / "nowhere.pkl")
    one_line(inspect_agent, folder, match="vec_normalize.pkl' is a symlink that leaves")


def test_a_symlink_inside_the_folder_is_fine(tmp_path):
    folder = hub_folder(tmp_path, config="normalize: false\n")
    (folder / "kwargs").mkdir()
    (folder / "kwargs" / "real.yml").write_text("gravity: -8.5\n")
    (folder / "env_kwargs.yml").symlink_to(Path("kwargs") / "real.yml")
    assert inspect_agent(folder).env_kwargs == {"gravity": -8.5}


@pytest.mark.parametrize("line", ["max_episode_steps: 10", "disable_env_checker: true", "render_mode: human",
                                  "seed: 3", "snapshot: replay"])
def test_env_kwargs_may_not_set_the_time_limit_or_what_the_evaluation_sets(line, tmp_path):
    folder = hub_folder(tmp_path, env_kwargs=line + "\n")
    key = line.split(":")[0]
    msg = one_line(inspect_agent, folder, match=f"env_kwargs in .* set '?{key}")
    assert ("time limit" in msg) == (key == "max_episode_steps")


def test_the_trusted_loader_refuses_a_zip_with_policy_pth_twice(tmp_path):
    parts = members(LUNAR)
    path = tmp_path / "twice.zip"
    with warnings.catch_warnings(), zipfile.ZipFile(path, "w") as archive:
        warnings.simplefilter("ignore")  # zipfile warns "Duplicate name"
        for name, raw in parts.items():
            archive.writestr(name, raw)
        archive.writestr("policy.pth", parts["policy.pth"])
    one_line(load_agent, path, algo="ppo", match="has the member 'policy.pth' twice")
    one_line(load_untrusted, path, env_id=LUNAR_ENV, algo="ppo", match="'policy.pth' twice")
