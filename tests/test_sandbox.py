"""run_limited: a runaway child (memory, CPU, file size, wall clock) is stopped and reported in one line."""

from __future__ import annotations

import base64
import io
import json
import pickle
import re
import zipfile
from pathlib import Path

import numpy as np
import pytest
import sandbox_targets as targets
import torch

from robust_rl.agents import load_agent
from robust_rl.security.sandbox import SandboxError, probe_untrusted, run_limited

ZOO = Path(__file__).resolve().parents[1] / "robust_rl" / "agents" / "zoo"


def stopped(kind: str, fn, *args, **limits) -> str:
    with pytest.raises(SandboxError) as info:
        run_limited(fn, *args, **limits)
    msg = str(info.value)
    assert info.value.kind == kind and msg and "\n" not in msg, (info.value.kind, msg)
    return msg


@pytest.fixture(scope="module")
def child_vm_mb() -> int:
    """The child's address space before it runs anything (the interpreter with torch), in MiB."""
    return run_limited(targets.status_and_arrays, 1, memory_mb=64 << 10)["vm_mb"]


def test_limits_privileges_and_results_cross_as_data():
    out = run_limited(targets.status_and_arrays, 5, memory_mb=4000, fsize_mb=3)
    assert out["no_new_privs"] == 1 and out["core"] == 0 and out["cap_eff"] == 0
    assert out["raise_limit"].startswith("refused"), out["raise_limit"]  # even as root: no CAP_SYS_RESOURCE
    assert out["as"] == 4000 << 20 and out["fsize"] == 3 << 20
    np.testing.assert_array_equal(out["array"], np.arange(5.0) ** 2)
    assert out["ints"].dtype == np.int32 and out["ints"].tolist() == [0, 1, 2]
    assert run_limited(targets.start_grandchild) == 0


def test_memory_hog_is_stopped(child_vm_mb):
    msg = stopped("memory", targets.hog_memory, memory_mb=child_vm_mb + 512)
    assert f"memory limit of {child_vm_mb + 512} MiB" in msg


def test_cpu_loop_is_stopped():
    assert "CPU time limit of 1 s exceeded" in stopped("cpu", targets.spin, cpu_s=1, wall_s=60)


def test_big_file_write_is_stopped(tmp_path):
    path = tmp_path / "big.bin"
    assert "file size limit of 1 MiB exceeded" in stopped("fsize", targets.write_big, str(path), 16, fsize_mb=1)
    assert path.stat().st_size <= 1 << 20


def test_wall_clock_limit():
    assert "wall-clock limit of 1.5 s" in stopped("wall", targets.sleep_forever, wall_s=1.5)


def test_a_stopped_child_takes_what_it_started_with_it(tmp_path):
    import time

    pid_file = tmp_path / "pid"
    # Under load the child (an interpreter importing torch) may need more than the wall limit just to start and
    # record the pid (seen at load average 60 with 8 s): then it was stopped before starting anything, which
    # tests nothing, so retry with a longer limit. Every try must still end in the wall-clock stop.
    for wall_s in (8, 30, 90):
        stopped("wall", targets.leave_grandchild, str(pid_file), wall_s=wall_s)
        if pid_file.exists() and pid_file.read_text():
            break
    pid = int(pid_file.read_text())
    for _ in range(300):  # killed with the child's process group; gone or a zombie awaiting its reaper
        status = Path(f"/proc/{pid}/status")
        if not status.exists() or re.search(r"State:\s*Z", status.read_text()):
            break
        time.sleep(0.1)
    else:
        raise AssertionError(f"grandchild {pid} survived the sandboxed child")


def test_child_errors_come_back_as_one_line():
    with pytest.raises(ValueError, match="^bad budget 'x'; pass a number$"):
        run_limited(targets.refuse, "bad budget 'x'; pass a number")
    with pytest.raises(TypeError, match="module-level function"):
        run_limited(lambda: 1)


class Payload:
    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return (exec, (f"open({self.marker!r}, 'w').write('pwned')",))


def test_untrusted_submission_in_the_sandbox(tmp_path):
    """End to end: a zoo model whose every serialised field carries a payload loads in the child, acts like
    load_agent's victim and writes no marker; a pickled policy.pth is refused with the loader's line."""
    marker = tmp_path / "pwned"
    src = ZOO / "ddqn-LunarLanderContinuous-v3" / "model.zip"
    with zipfile.ZipFile(src) as z:
        members = {n: z.read(n) for n in z.namelist()}
    data = json.loads(members["data"])
    payload = base64.b64encode(pickle.dumps(Payload(marker))).decode()
    for value in data.values():
        if isinstance(value, dict) and ":serialized:" in value:
            value[":serialized:"] = payload
    members["data"] = json.dumps(data).encode()
    hostile = tmp_path / "model.zip"
    with zipfile.ZipFile(hostile, "w") as z:
        for name, raw in members.items():
            z.writestr(name, raw)
    ref = load_agent("zoo:ddqn-LunarLanderContinuous-v3")
    obs = np.random.default_rng(0).uniform(-1, 1, size=(32, 8)).astype(np.float32)
    out = run_limited(probe_untrusted, str(hostile), kwargs={"env_id": "LunarLanderContinuous-v3", "algo": "ddqn",
                                                              "obs": obs}, memory_mb=8192, cpu_s=120)
    assert out["victim"] == "NAFVictim" and not marker.exists()
    np.testing.assert_allclose(out["actions"], ref.act(obs), rtol=0, atol=1e-6)
    buf = io.BytesIO()
    torch.save(Payload(marker), buf)
    members["policy.pth"] = buf.getvalue()
    with zipfile.ZipFile(hostile, "w") as z:
        for name, raw in members.items():
            z.writestr(name, raw)
    with pytest.raises(ValueError, match="weights_only") as info:
        run_limited(probe_untrusted, str(hostile), kwargs={"env_id": "LunarLanderContinuous-v3", "algo": "ddqn"})
    assert "\n" not in str(info.value) and not marker.exists()


def _blas_threads() -> dict:
    import ctypes
    import os

    import numpy  # noqa: F401  (maps numpy's OpenBLAS)

    from robust_rl.security.rlimits import openblas_libs

    counts = []
    for lib in openblas_libs():
        for name in ("scipy_openblas_get_num_threads64_", "scipy_openblas_get_num_threads", "openblas_get_num_threads"):
            if hasattr(lib, name):
                getattr(lib, name).restype = ctypes.c_int
                counts.append(int(getattr(lib, name)()))
                break
    return {"env": {v: os.environ.get(v) for v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")},
            "openblas_threads": counts}


def test_children_run_single_threaded_blas() -> None:
    """A cell is accounted one core: its OpenBLAS pools run one thread, even when the forkserver had loaded numpy
    with more, and what it starts inherits the setting."""
    from robust_rl.security.sandbox import run_limited

    got = run_limited(_blas_threads, cpu_s=30)
    assert got["env"] == {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    assert got["openblas_threads"] and set(got["openblas_threads"]) == {1}, got


def test_set_blas_threads_sets_every_loaded_openblas() -> None:
    from robust_rl.security.sandbox import set_blas_threads

    before = _blas_threads()["openblas_threads"]
    try:
        assert set_blas_threads(2) >= 1 and set(_blas_threads()["openblas_threads"]) == {2}
        assert set_blas_threads(1) >= 1 and set(_blas_threads()["openblas_threads"]) == {1}
    finally:
        set_blas_threads(before[0] if before else 1)


def test_bad_input_is_one_line_and_a_bug_keeps_its_traceback():
    from robust_rl.security.sandbox import SandboxBug

    with pytest.raises(SandboxError) as err:
        run_limited(targets.raise_user_error, "x", memory_mb=4096, cpu_s=60)
    assert str(err.value) == "bad value 'x'; pass a good one"  # no "sandboxed ... failed: UserError:" prefix
    with pytest.raises(SandboxBug) as bug:
        run_limited(targets.raise_bug, memory_mb=4096, cpu_s=60)
    assert not isinstance(bug.value, ValueError)  # so the CLI does not print it as a user's mistake
    assert "KeyError" in str(bug.value) and "raise_bug" in str(bug.value) and "Traceback" in str(bug.value)
    with pytest.raises(SandboxBug, match="broadcast") as bug:  # a plain ValueError is a bug too
        run_limited(targets.raise_plain_value_error, memory_mb=4096, cpu_s=60)
    assert "Traceback" in str(bug.value)
