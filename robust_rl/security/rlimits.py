"""The limits a sandboxed child sets on itself: rlimits, no new privileges, no capabilities, one BLAS thread."""

from __future__ import annotations

import ctypes
import os
import resource
import sys

PR_SET_NO_NEW_PRIVS = 38
_LINUX_CAPABILITY_VERSION_3 = 0x20080522

#: BLAS thread pools of the limited children (set in each child by ``limit_this_process``): one thread per
#: child, so a cell uses the one core it is accounted for and ``workers`` cells never oversubscribe the machine.
#: OpenBLAS's gemm gives bit-identical results with 1 or 2 threads at the sizes our policies use (checked).
BLAS_THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")

_BLAS_SETTERS = ("scipy_openblas_set_num_threads64_", "scipy_openblas_set_num_threads", "openblas_set_num_threads64_",
                 "openblas_set_num_threads")

__all__ = ["BLAS_THREAD_VARS", "PR_SET_NO_NEW_PRIVS", "limit_this_process", "openblas_libs", "set_blas_threads",
           "set_limits"]


class _CapHeader(ctypes.Structure):
    _fields_ = [("version", ctypes.c_uint32), ("pid", ctypes.c_int)]


class _CapData(ctypes.Structure):
    _fields_ = [("effective", ctypes.c_uint32), ("permitted", ctypes.c_uint32), ("inheritable", ctypes.c_uint32)]


def set_limits(limits: dict) -> None:
    """On this process: no core dumps, ``RLIMIT_FSIZE`` of ``fsize_mb``, ``RLIMIT_CPU`` of ``cpu_s`` more CPU
    seconds than used so far (SIGXCPU, then SIGKILL 5 s later), ``RLIMIT_AS`` of ``memory_mb``; as root with
    ``drop_caps``, every capability dropped; then ``PR_SET_NO_NEW_PRIVS``. OSError when a step fails."""
    mib = 1 << 20
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
    resource.setrlimit(resource.RLIMIT_FSIZE, (limits["fsize_mb"] * mib, limits["fsize_mb"] * mib))
    cpu = int(limits["cpu_s"])
    used = int(resource.getrusage(resource.RUSAGE_SELF).ru_utime + resource.getrusage(resource.RUSAGE_SELF).ru_stime)
    resource.setrlimit(resource.RLIMIT_CPU, (used + cpu, used + cpu + 5))  # SIGXCPU first, SIGKILL 5 s later
    resource.setrlimit(resource.RLIMIT_AS, (limits["memory_mb"] * mib, limits["memory_mb"] * mib))
    libc = ctypes.CDLL(None, use_errno=True)
    if limits["drop_caps"] and os.geteuid() == 0:
        empty = (_CapData * 2)()  # version 3: two 32-bit words per set, all zero
        if libc.capset(ctypes.byref(_CapHeader(_LINUX_CAPABILITY_VERSION_3, 0)), empty) != 0:
            raise OSError(ctypes.get_errno(), "capset (dropping capabilities) failed")
    if libc.prctl(PR_SET_NO_NEW_PRIVS, 1, 0, 0, 0) != 0:
        raise OSError(ctypes.get_errno(), "prctl(PR_SET_NO_NEW_PRIVS) failed")


def limit_this_process(limits: dict) -> None:
    """What a sandboxed worker does before calling its function: torch's and every OpenBLAS's threads down to
    ``torch_threads`` / one (and the BLAS variables for what it starts), then ``set_limits``."""
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(int(limits["torch_threads"]))
    for var in BLAS_THREAD_VARS:  # for what the child starts; numpy's pool is set directly below
        os.environ[var] = "1"
    set_blas_threads(1)
    set_limits(limits)


def openblas_libs() -> list:
    """The OpenBLAS libraries mapped into this process (numpy's and scipy's wheels bundle their own)."""
    try:
        with open("/proc/self/maps") as fh:
            paths = sorted({line.split()[-1] for line in fh if "openblas" in line.lower() and "/" in line})
    except OSError:
        return []
    libs = []
    for path in paths:
        try:
            libs.append(ctypes.CDLL(path))
        except OSError:
            continue
    return libs


def set_blas_threads(n: int) -> int:
    """Set every loaded OpenBLAS's thread count to ``n`` (the forkserver may have loaded numpy before the
    environment variables were set); returns how many libraries took it."""
    done = 0
    for lib in openblas_libs():
        for name in _BLAS_SETTERS:
            if hasattr(lib, name):
                getattr(lib, name)(ctypes.c_int(int(n)))
                done += 1
                break
    return done
