"""Reading an untrusted zip (an SB3 model, an ``.npz``) into memory with size caps, never onto disk.

A zip's central directory declares every member's sizes; a zip bomb declares (or, with a forged header,
hides) a huge uncompressed size behind a small file. ``read_members`` refuses before decompressing when the
declared member count, per-member size, total size or compression ratio exceeds its caps, and then reads
each wanted member in chunks, counting the bytes it actually gets, so a member that inflates past its cap
is stopped there whatever its header says. Nothing is extracted; the bytes stay in memory.

``plain_json`` parses SB3's ``data`` member as JSON and nothing else (no ``json_to_data``, no cloudpickle).
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path

_CHUNK = 1 << 20


@dataclass(frozen=True)
class ZipLimits:
    """Caps for an untrusted zip. The defaults fit SB3 models of a few million parameters with room to spare
    (the zoo's largest, ddqn-BipedalWalker-v3, is 2.2 MB)."""

    max_file_bytes: int = 512 << 20
    max_members: int = 64
    max_member_bytes: int = 256 << 20
    max_total_bytes: int = 512 << 20
    max_ratio: float = 100.0  # uncompressed / compressed, checked for members over ratio_floor bytes
    ratio_floor: int = 1 << 20


DEFAULT_LIMITS = ZipLimits()


def _mib(n: int) -> str:
    return f"{n / (1 << 20):.1f} MiB"


def read_members(path: str | Path, required: tuple[str, ...], optional: tuple[str, ...] = (), *,
                 limits: ZipLimits = DEFAULT_LIMITS, what: str = "model") -> dict[str, bytes]:
    """The bytes of the ``required`` (ValueError if absent) and present ``optional`` members of the zip
    ``path``, read under ``limits``. ValueError (one line) for anything over a cap or malformed."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{what} file {str(path)!r} not found; pass the path of the submitted file")
    size = os.path.getsize(path)
    if size > limits.max_file_bytes:
        raise ValueError(f"{what} file {str(path)!r} is {_mib(size)}, over the {_mib(limits.max_file_bytes)} cap "
                         "for untrusted files; submit a smaller model")
    try:
        with zipfile.ZipFile(path) as archive:
            infos = archive.infolist()
            _check_directory(path, infos, limits, what)
            by_name = {info.filename: info for info in infos}
            missing = [name for name in required if name not in by_name]
            if missing:
                raise ValueError(f"{what} file {str(path)!r} has no {', '.join(repr(m) for m in missing)} member; "
                                 "save SB3 models with model.save(path) (stats with convert-stats)")
            return {name: _read_capped(archive, by_name[name], limits, path, what)
                    for name in (*required, *optional) if name in by_name}
    except zipfile.BadZipFile as exc:
        raise ValueError(f"{what} file {str(path)!r} is not a valid zip (truncated or corrupt: "
                         f"{str(exc).splitlines()[0] if str(exc) else 'bad zip'}); re-save and resubmit it") from None
    except (EOFError, OSError, NotImplementedError, RuntimeError) as exc:  # truncated stream, unsupported method
        raise ValueError(f"{what} file {str(path)!r} cannot be read as a zip ({type(exc).__name__}); "
                         "re-save and resubmit it") from None


def _check_directory(path: Path, infos: list[zipfile.ZipInfo], limits: ZipLimits, what: str) -> None:
    if len(infos) > limits.max_members:
        raise ValueError(f"{what} file {str(path)!r} has {len(infos)} members, over the cap of {limits.max_members}; "
                         "submit the file model.save wrote")
    names = [info.filename for info in infos]
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise ValueError(f"{what} file {str(path)!r} has the member {dup!r} twice; submit the file model.save wrote")
    total = 0
    for info in infos:
        if info.flag_bits & 0x1:
            raise ValueError(f"{what} file {str(path)!r} has an encrypted member {info.filename!r}; "
                             "submit an unencrypted zip")
        if info.file_size > limits.max_member_bytes:
            raise ValueError(f"{what} file {str(path)!r}: member {info.filename!r} inflates to "
                             f"{_mib(info.file_size)}, over the {_mib(limits.max_member_bytes)} cap (zip bomb?)")
        if info.file_size > limits.ratio_floor and info.file_size > limits.max_ratio * max(info.compress_size, 1):
            ratio = info.file_size / max(info.compress_size, 1)
            raise ValueError(f"{what} file {str(path)!r}: member {info.filename!r} has compression ratio "
                             f"{ratio:.0f}, over the cap of {limits.max_ratio:.0f} (zip bomb?)")
        total += info.file_size
    if total > limits.max_total_bytes:
        raise ValueError(f"{what} file {str(path)!r} inflates to {_mib(total)} in all, over the "
                         f"{_mib(limits.max_total_bytes)} cap (zip bomb?)")


def _read_capped(archive: zipfile.ZipFile, info: zipfile.ZipInfo, limits: ZipLimits, path: Path,
                 what: str) -> bytes:
    cap = min(limits.max_member_bytes, max(info.file_size, 0))
    parts: list[bytes] = []
    got = 0
    with archive.open(info) as fh:
        while True:
            chunk = fh.read(min(_CHUNK, cap + 1 - got))
            if not chunk:
                break
            got += len(chunk)
            if got > cap:  # inflates past what its header declares: a forged header
                raise ValueError(f"{what} file {str(path)!r}: member {info.filename!r} inflates past its declared "
                                 f"{info.file_size} bytes (forged header, zip bomb?)")
            parts.append(chunk)
    return b"".join(parts)


def plain_json(raw: bytes, path: str | Path, member: str = "data") -> dict:
    """``raw`` parsed as plain JSON (an object); ValueError (one line) otherwise. Values SB3 serialised with
    cloudpickle stay what they are in the file: dicts whose ``":serialized:"`` string nobody decodes."""
    try:
        data = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError, ValueError) as exc:
        raise ValueError(f"{str(path)!r}: member {member!r} is not plain JSON ({type(exc).__name__}); "
                         "save SB3 models with model.save(path)") from None
    if not isinstance(data, dict):
        raise ValueError(f"{str(path)!r}: member {member!r} is JSON but not an object; "
                         "save SB3 models with model.save(path)")
    return data
