"""The platform a number was computed on: what makes floating-point results differ between machines.

Float32 matrix products round differently with another BLAS kernel (OpenBLAS picks one per processor), another
SIMD level in torch, or another library version, and chaotic dynamics amplify the difference. So a stored
result is reproduced *bit for bit* only on the platform that wrote it; elsewhere the comparison is statistical.
``platform_record()`` is what cards and leaderboard entries store, and ``platform_differences(a, b)`` names
the keys on which two records differ (an empty list means the same platform).
"""

from __future__ import annotations

import os
import platform as _platform
from typing import Any

__all__ = ["platform_record", "platform_differences", "describe_differences", "FLOAT_KEYS"]

#: The keys of a record that change floating-point results. Others (hostname, thread counts of idle pools)
#: are not recorded at all.
FLOAT_KEYS = ("machine", "processor", "python", "numpy", "torch", "torch_cpu_capability", "mujoco", "gymnasium",
              "box2d", "stable_baselines3", "blas", "openblas_coretype")


def _processor() -> str:
    """The processor's model name (Linux: /proc/cpuinfo; elsewhere what ``platform`` reports)."""
    fields: dict[str, str] = {}
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as fh:
            for line in fh:
                if not line.strip():
                    break  # the first processor's block is enough
                key, _, value = line.partition(":")
                fields[key.strip().lower()] = value.strip()
    except OSError:
        pass
    if "model name" in fields:
        ident = ", ".join(f"{k} {fields[k]}" for k in ("cpu family", "model", "stepping") if k in fields)
        return f"{fields['model name']} ({ident})" if ident else fields["model name"]
    return _platform.processor() or _platform.machine()


def _version(module: str) -> str | None:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(module)
    except PackageNotFoundError:
        return None


def _blas() -> list[str]:
    """The BLAS libraries loaded in this process, as ``internal_api version kernel`` (threadpoolctl's view)."""
    try:
        from threadpoolctl import threadpool_info
    except ImportError:  # pragma: no cover - a dependency; recorded as unknown rather than guessed
        return ["unknown (threadpoolctl not installed)"]
    out = []
    for lib in threadpool_info():
        if lib.get("user_api") != "blas":
            continue
        out.append(" ".join(str(x) for x in (lib.get("internal_api"), lib.get("version"), lib.get("architecture"))
                            if x))
    return sorted(set(out))


def platform_record() -> dict[str, Any]:
    """This process's platform: processor, library versions, BLAS kernel and torch's SIMD level."""
    import numpy  # noqa: F401  (loads numpy's BLAS, so threadpoolctl sees it)
    import torch

    return {
        "machine": _platform.machine(),
        "processor": _processor(),
        "python": _platform.python_version(),
        "numpy": _version("numpy"),
        "torch": torch.__version__,
        "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "mujoco": _version("mujoco"),
        "gymnasium": _version("gymnasium"),
        "box2d": _version("box2d") or _version("box2d-py"),
        "stable_baselines3": _version("stable_baselines3"),
        "blas": _blas(),
        "openblas_coretype": os.environ.get("OPENBLAS_CORETYPE"),
    }


def platform_differences(recorded: dict[str, Any] | None, current: dict[str, Any] | None = None) -> list[str]:
    """The float-relevant keys on which ``recorded`` and ``current`` (default: this process) differ.

    A missing record (results written before platforms were recorded) differs on every key: it cannot be
    shown to be the same platform, so comparisons with it are statistical."""
    if current is None:
        current = platform_record()
    if not recorded:
        return ["(not recorded)"]
    return [k for k in FLOAT_KEYS if recorded.get(k) != current.get(k)]


def describe_differences(recorded: dict[str, Any] | None, current: dict[str, Any] | None = None) -> str:
    """One line: ``processor 'A' -> 'B'; numpy 2.3 -> 2.4`` (or ``not recorded``)."""
    if current is None:
        current = platform_record()
    keys = platform_differences(recorded, current)
    if keys == ["(not recorded)"]:
        return "the stored result records no platform"
    return "; ".join(f"{k} {recorded.get(k)!r} -> {current.get(k)!r}" for k in keys)
