"""Observation statistics for untrusted submissions: an ``.npz`` read without unpickling.

The only accepted form is an ``.npz`` with exactly the arrays ``mean`` and ``var`` (the observation's
shape) and the scalars ``clip_obs`` and ``epsilon`` — plus, optionally, the scalar ``reward_std``: VecNormalize's
return std sqrt(ret_rms.var + epsilon) when the agent trained with ``norm_reward=True``, by which its critic's
values are scaled (the planning attack's critic bootstrap undoes it; without it the critic is read in the
units it was trained in, which understates it ~100× on MuJoCo) — read member by member under the zip caps of
:mod:`robust_rl.security.safe_zip` with ``np.load(..., allow_pickle=False)``: an object array (a pickle inside
the ``.npz``) is refused, not loaded. ``VecNormalize.load`` is a raw ``pickle.load``, so a ``vecnormalize.pkl``
is refused too; its owner converts it on their own machine with :func:`convert_stats`
(``robust-rl leaderboard convert-stats vecnormalize.pkl``), which does unpickle and says so.
"""

from __future__ import annotations

import io
import pickle
import sys
import zipfile
from pathlib import Path

import numpy as np

from robust_rl.agents.victims import ObsNormalizer
from robust_rl.errors import UserError
from robust_rl.io import atomic_path
from robust_rl.security.safe_zip import ZipLimits, read_members

STATS_KEYS = ("mean", "var", "clip_obs", "epsilon")
OPTIONAL_KEYS = ("reward_std",)
STATS_LIMITS = ZipLimits(max_file_bytes=64 << 20, max_members=16, max_member_bytes=16 << 20,
                         max_total_bytes=64 << 20)
CONVERT_WARNING = ("robust-rl: warning: convert-stats unpickles {path!r} (VecNormalize.load is pickle.load): "
                   "it runs any code the file holds; convert only statistics you saved yourself")


def _fix() -> str:
    return ("save arrays mean, var and scalars clip_obs, epsilon with np.savez, or convert your own "
            "vecnormalize.pkl with `robust-rl leaderboard convert-stats`")


def read_obs_stats(path: str | Path, obs_shape: tuple[int, ...] | None = None) -> dict:
    """The validated statistics of the ``.npz`` ``path``: ``{"mean", "var": float64 arrays, "clip_obs",
    "epsilon": float, "reward_std": float or None}``. ValueError (one line) for a pickle, a missing or extra
    key, an object array, a shape other than ``obs_shape``, a non-finite value, a negative variance or a
    non-positive ``clip_obs``."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"observation statistics {str(path)!r} not found; pass an .npz ({_fix()})")
    with open(path, "rb") as fh:
        magic = fh.read(4)
    if magic[:2] != b"PK":
        kind = "a pickle (e.g. VecNormalize.save)" if magic[:1] == b"\x80" else "not an .npz"
        raise UserError(f"observation statistics {str(path)!r} are {kind}; untrusted statistics are never "
                         f"unpickled: {_fix()}")
    keys = STATS_KEYS + OPTIONAL_KEYS
    members = read_members(path, (), tuple(f"{k}.npy" for k in keys), limits=STATS_LIMITS,
                           what="observation statistics")
    with zipfile.ZipFile(path) as archive:  # names only, to refuse extra arrays by name
        names = archive.namelist()
    extra = sorted(set(names) - {f"{k}.npy" for k in keys})
    if extra:
        raise UserError(f"observation statistics {str(path)!r} hold unknown arrays "
                         f"{', '.join(n.removesuffix('.npy') for n in extra)}; keep only {', '.join(STATS_KEYS)} "
                         f"(and optionally {', '.join(OPTIONAL_KEYS)})")
    missing = [k for k in STATS_KEYS if f"{k}.npy" not in members]
    if missing:
        raise UserError(f"observation statistics {str(path)!r} lack {', '.join(missing)}; {_fix()}")
    arrays = {}
    for key in [k for k in keys if f"{k}.npy" in members]:
        _check_npy_header(path, key, members[f"{key}.npy"])
        try:
            arr = np.load(io.BytesIO(members[f"{key}.npy"]), allow_pickle=False)
        except ValueError as exc:  # "Object arrays cannot be loaded when allow_pickle=False", bad header
            raise UserError(f"observation statistics {str(path)!r}: {key!r} cannot be read without unpickling "
                             f"({str(exc).splitlines()[0]}); {_fix()}") from None
        except (OSError, EOFError) as exc:
            raise UserError(f"observation statistics {str(path)!r}: {key!r} is corrupt ({type(exc).__name__}); "
                             f"{_fix()}") from None
        if not isinstance(arr, np.ndarray) or arr.dtype.kind not in "fiu":
            raise UserError(f"observation statistics {str(path)!r}: {key!r} has dtype {getattr(arr, 'dtype', '?')}, "
                             f"not a number; {_fix()}")
        arrays[key] = arr.astype(np.float64)
    return _validate(path, arrays, obs_shape)


def _check_npy_header(path: Path, key: str, raw: bytes) -> None:
    """Refuse an array whose header declares more data than the member holds (np.load would allocate the
    declared size first) or a dtype that needs unpickling."""
    fmt = np.lib.format
    try:
        fh = io.BytesIO(raw)
        version = fmt.read_magic(fh)
        reader = fmt.read_array_header_1_0 if version == (1, 0) else fmt.read_array_header_2_0
        shape, _fortran, dtype = reader(fh, max_header_size=10_000)
    except Exception as exc:
        raise UserError(f"observation statistics {str(path)!r}: {key!r} is not a valid .npy array "
                         f"({type(exc).__name__}); {_fix()}") from None
    if dtype.hasobject:
        raise UserError(f"observation statistics {str(path)!r}: {key!r} cannot be read without unpickling "
                         f"(an object array); {_fix()}")
    if int(np.prod(shape, dtype=object)) * dtype.itemsize > len(raw):
        raise UserError(f"observation statistics {str(path)!r}: {key!r} declares shape {shape} but holds "
                         f"{len(raw)} bytes; {_fix()}")


def _validate(path: Path, arrays: dict, obs_shape: tuple[int, ...] | None) -> dict:
    mean, var = arrays["mean"], arrays["var"]
    for key in ("clip_obs", "epsilon", *[k for k in OPTIONAL_KEYS if k in arrays]):
        if arrays[key].shape != ():
            raise UserError(f"observation statistics {str(path)!r}: {key!r} must be a scalar, got shape "
                             f"{arrays[key].shape}; {_fix()}")
    want = tuple(obs_shape) if obs_shape is not None else mean.shape
    for key, arr in (("mean", mean), ("var", var)):
        if arr.shape != want:
            raise UserError(f"observation statistics {str(path)!r}: {key!r} has shape {arr.shape} but the env's "
                             f"observations have shape {want}; use the statistics of this env")
    for key, arr in arrays.items():
        if not np.all(np.isfinite(arr)):
            raise UserError(f"observation statistics {str(path)!r}: {key!r} holds NaN or inf; "
                             "recompute the statistics")
    if np.any(var < 0):
        raise UserError(f"observation statistics {str(path)!r}: 'var' has negative entries "
                         f"(min {var.min():g}); a variance is >= 0")
    clip_obs, epsilon = float(arrays["clip_obs"]), float(arrays["epsilon"])
    if not clip_obs > 0:
        raise UserError(f"observation statistics {str(path)!r}: clip_obs must be > 0 (VecNormalize's default "
                         f"is 10.0), got {clip_obs!r}")
    if epsilon < 0 or np.any(var + epsilon <= 0):
        raise UserError(f"observation statistics {str(path)!r}: var + epsilon must be > 0 everywhere "
                         f"(epsilon {epsilon!r}; VecNormalize's default is 1e-8)")
    reward_std = float(arrays["reward_std"]) if "reward_std" in arrays else None
    if reward_std is not None and not reward_std > 0:
        raise UserError(f"observation statistics {str(path)!r}: reward_std must be > 0 (VecNormalize's "
                         f"sqrt(ret_rms.var + epsilon)), got {reward_std!r}; drop it if rewards were not normalised")
    return {"mean": mean, "var": var, "clip_obs": clip_obs, "epsilon": epsilon, "reward_std": reward_std}


def load_obs_stats(path: str | Path, obs_shape: tuple[int, ...] | None = None) -> ObsNormalizer:
    """An :class:`ObsNormalizer` from the ``.npz`` ``path`` (see :func:`read_obs_stats`)."""
    return normalizer_from(read_obs_stats(path, obs_shape))


def normalizer_from(stats: dict) -> ObsNormalizer:
    """The :class:`ObsNormalizer` of statistics :func:`read_obs_stats` returned."""
    return ObsNormalizer(stats["mean"], stats["var"], stats["epsilon"], stats["clip_obs"])


def convert_stats(vecnormalize_pkl: str | Path, out_npz: str | Path | None = None) -> Path:
    """Convert the owner's own ``VecNormalize`` pickle into the ``.npz`` untrusted submissions use.

    This UNPICKLES ``vecnormalize_pkl`` (VecNormalize.load is pickle.load) and prints a warning saying so:
    run it only on a file you saved yourself. Writes ``out_npz`` (default: the pickle's path with ``.npz``)
    atomically, re-reads it with :func:`read_obs_stats` and returns its path."""
    src = Path(vecnormalize_pkl)
    if not src.is_file():
        raise UserError(f"VecNormalize statistics {str(src)!r} not found; pass the vecnormalize.pkl you saved")
    out = Path(out_npz) if out_npz is not None else src.with_suffix(".npz")
    if out.suffix != ".npz":
        raise UserError(f"output {str(out)!r} must end in .npz (np.savez adds it otherwise); e.g. --out stats.npz")
    print(CONVERT_WARNING.format(path=str(src)), file=sys.stderr)
    try:
        with open(src, "rb") as fh:
            vn = pickle.load(fh)
    except Exception as exc:
        raise UserError(f"cannot unpickle {str(src)!r} ({type(exc).__name__}); pass the file "
                         "VecNormalize.save wrote") from None
    rms = getattr(vn, "obs_rms", None)
    if rms is None or not hasattr(rms, "mean") or not hasattr(rms, "var"):
        raise UserError(f"{str(src)!r} does not hold VecNormalize statistics (no obs_rms.mean/var; dict "
                         "observation spaces are not supported); pass the file VecNormalize.save wrote")
    if not getattr(vn, "norm_obs", True):
        raise UserError(f"{str(src)!r} does not normalise observations (norm_obs=False); submit without "
                         "--obs-norm")
    arrays = {"mean": np.asarray(rms.mean, dtype=np.float64), "var": np.asarray(rms.var, dtype=np.float64),
              "clip_obs": np.float64(vn.clip_obs), "epsilon": np.float64(vn.epsilon)}
    ret = getattr(vn, "ret_rms", None)
    if getattr(vn, "norm_reward", False) and ret is not None:  # the critic's values are in these units
        arrays["reward_std"] = np.float64(np.sqrt(float(ret.var) + float(vn.epsilon)))
    _validate(src, arrays, None)
    with atomic_path(out, mkdir=True) as tmp:
        np.savez(tmp, **arrays)
    read_obs_stats(out)
    return out
