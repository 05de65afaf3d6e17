"""Files written whole or not at all, and their sha256: the file helpers every floor uses.

``atomic_write(path, data)`` and ``with atomic_path(path) as tmp:`` write beside ``path`` and rename over it,
so a reader (or a rerun after a kill) sees the old file or the new one, never half of one. Dependency-free.
"""

from __future__ import annotations

import hashlib
import os
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = ["atomic_path", "atomic_write", "sha256_file"]

_CHUNK = 1 << 20


def sha256_file(path: str | os.PathLike) -> str:
    """The hex sha256 of the file at ``path`` (read in 1 MiB chunks)."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(_CHUNK), b""):
            digest.update(chunk)
    return digest.hexdigest()


def _temporary(path: Path) -> Path:
    """A hidden name beside ``path``, unique per process and thread, that keeps ``path``'s suffix (writers such
    as ``np.savez`` or SB3's ``save`` add their own suffix to a name without it)."""
    return path.with_name(f".{path.stem}.{os.getpid()}-{threading.get_ident()}.tmp{path.suffix}")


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
