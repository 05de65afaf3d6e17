"""Files written whole or not at all, and their sha256: the file helpers every floor uses.

``atomic_write(path, data)`` and ``with atomic_path(path) as tmp:`` write beside ``path`` and rename over it,
so a reader (or a rerun after a kill) sees the old file or the new one, never half of one. ``with
atomic_dir(path) as tmp:`` does the same for a folder (a checkpoint, a zoo agent). Dependency-free.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = ["atomic_dir", "atomic_path", "atomic_write", "sha256_file"]

_CHUNK = 1 << 20


def sha256_file(path: str | os.PathLike) -> str:
    """The hex sha256 of the file at ``path`` (read in 1 MiB chunks)."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(_CHUNK), b""):
            digest.update(chunk)
    return digest.hexdigest()


def _temporary(path: Path, suffix: str | None = None) -> Path:
    """A hidden name beside ``path``, unique per process and thread, that keeps ``path``'s suffix (writers such
    as ``np.savez`` or SB3's ``save`` add their own suffix to a name without it)."""
    stem, suffix = (path.stem, path.suffix) if suffix is None else (path.name, suffix)
    return path.with_name(f".{stem}.{os.getpid()}-{threading.get_ident()}.tmp{suffix}")


@contextmanager
def atomic_path(path: str | os.PathLike, *, mkdir: bool = False) -> Iterator[Path]:
    """A temporary path beside ``path`` for the block to write to; renamed over ``path`` when the block ends
    without an error, removed when it raises. ``mkdir``: create ``path``'s folder first."""
    path = Path(path)
    if mkdir:
        path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _temporary(path)
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def atomic_write(path: str | os.PathLike, data: str | bytes, *, mkdir: bool = False) -> Path:
    """Write ``data`` (text is UTF-8) to ``path`` atomically; returns ``path``."""
    with atomic_path(path, mkdir=mkdir) as tmp:
        tmp.write_bytes(data.encode() if isinstance(data, str) else data)
    return Path(path)


@contextmanager
def atomic_dir(path: str | os.PathLike, *, mkdir: bool = False) -> Iterator[Path]:
    """A new empty folder beside ``path`` for the block to fill. When the block ends without an error, what was
    at ``path`` is removed and the folder renamed to ``path``, so ``path`` is never a half-filled folder (a kill
    between the two leaves no ``path``, and the old one is gone); when the block raises, the folder is removed
    and ``path`` kept. ``mkdir``: create ``path``'s parent first."""
    path = Path(path)
    if mkdir:
        path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _temporary(path, suffix="")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    try:
        yield tmp
        shutil.rmtree(path, ignore_errors=True)
        os.replace(tmp, path)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
