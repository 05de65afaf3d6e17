"""Functions the sandbox tests run in a child process (module level, so they pickle by reference)."""

from __future__ import annotations

import os
import re

import numpy as np


def status_and_arrays(n: int) -> dict:
    """NoNewPrivs and the rlimits as the child sees them, and an array to carry back."""
    import resource

    status = open("/proc/self/status").read()
    raised = "raised"
    try:  # a compromised child trying to lift its own cap
        resource.setrlimit(resource.RLIMIT_AS, (resource.RLIM_INFINITY, resource.RLIM_INFINITY))
    except (ValueError, OSError) as exc:
        raised = f"refused: {exc}"
    return {"no_new_privs": int(re.search(r"NoNewPrivs:\s*(\d)", status).group(1)), "raise_limit": raised,
            "cap_eff": int(re.search(r"CapEff:\s*([0-9a-f]+)", status).group(1), 16),
            "as": resource.getrlimit(resource.RLIMIT_AS)[0], "fsize": resource.getrlimit(resource.RLIMIT_FSIZE)[0],
            "core": resource.getrlimit(resource.RLIMIT_CORE)[0], "pid": os.getpid(),
            "vm_mb": int(re.search(r"VmSize:\s*(\d+)", status).group(1)) >> 10,
            "array": np.arange(n, dtype=np.float64) ** 2, "ints": np.arange(3, dtype=np.int32)}


def hog_memory(chunk_mb: int = 64, max_gb: int = 64) -> int:
    """Touch memory chunk after chunk until the address-space limit stops it."""
    chunks = []
    for _ in range(max_gb * 1024 // chunk_mb):
        chunks.append(np.ones(chunk_mb << 17))  # 8-byte floats: chunk_mb MiB, every page written
    return len(chunks)


def spin() -> int:
    """A CPU loop that never ends."""
    n = 0
    while True:
        n += 1


def write_big(path: str, mb: int) -> int:
    """Write ``mb`` MiB to ``path``."""
    block = b"x" * (1 << 20)
    with open(path, "wb") as fh:
        for _ in range(mb):
            fh.write(block)
            fh.flush()
    return mb


def sleep_forever() -> None:
    import time

    while True:
        time.sleep(1)


def refuse(message: str) -> None:
    from robust_rl.errors import UserError

    raise UserError(message)


def raise_plain_value_error() -> None:
    """A numpy-style ValueError of our code: a bug, not bad input."""
    raise ValueError("operands could not be broadcast together with shapes (3,) (4,)")


def start_grandchild() -> int:
    """The sandboxed child may start processes of its own (env servers, vec envs): exit code of one."""
    import multiprocessing

    proc = multiprocessing.get_context("fork").Process(target=os.getpid)
    proc.start()
    proc.join()
    return proc.exitcode


def leave_grandchild(pid_file: str) -> None:
    """Start a long-lived process, record its pid, then hang: the parent's wall-clock limit must end both."""
    import subprocess
    import time

    proc = subprocess.Popen(["sleep", "600"])
    with open(pid_file, "w") as fh:
        fh.write(str(proc.pid))
    while True:
        time.sleep(1)


def record_family(pid_file: str) -> None:
    """Start a long-lived process, record ``<own pid> <parent pid> <its pid>``, then hang (for kill -9 tests)."""
    import subprocess
    import time

    proc = subprocess.Popen(["sleep", "600"])
    tmp = pid_file + ".tmp"
    with open(tmp, "w") as fh:
        fh.write(f"{os.getpid()} {os.getppid()} {proc.pid}")
    os.replace(tmp, pid_file)
    while True:
        time.sleep(1)


def raise_user_error(value: str) -> None:
    """Bad input: the parent must show this one line as it is."""
    from robust_rl.errors import UserError

    raise UserError(f"bad value {value!r}; pass a good one")


def raise_bug() -> None:
    """A bug in our code: the parent must keep its traceback."""
    return {}["missing"]
