"""Reading an untrusted zip (an SB3 model, an ``.npz``) into memory with size caps, never onto disk.

A zip's central directory declares every member's sizes; a zip bomb declares (or, with a forged header,
hides) a huge uncompressed size behind a small file. ``read_members`` refuses before decompressing when the
declared member count, per-member size, total size or compression ratio exceeds its caps, and then reads
each wanted member in chunks, counting the bytes it actually gets, so a member that inflates past its cap
is stopped there whatever its header says. Nothing is extracted; the bytes stay in memory.

``plain_json`` parses SB3's ``data`` member as JSON and nothing else (no ``json_to_data``, no cloudpickle).
"""

from __future__ import annotations

import io
import json
import os
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from robust_rl.errors import UserError, short

_CHUNK = 1 << 20


@dataclass(frozen=True)
class ZipLimits:
    """Caps for an untrusted zip. The defaults fit SB3 models of a few million parameters with room to spare
    (the zoo's largest, ddqn-BipedalWalker-v3, is 2.2 MB). ``max_directory_bytes`` caps the central directory
    that ``zipfile`` parses into one Python object per entry, before it does (a 63 MB directory of empty
    entries costs it 640 MB and 13 s)."""

    max_file_bytes: int = 512 << 20
    max_members: int = 64
    max_member_bytes: int = 256 << 20
    max_total_bytes: int = 512 << 20
    max_ratio: float = 100.0  # uncompressed / compressed, checked for members over ratio_floor bytes
    ratio_floor: int = 1 << 20
    max_directory_bytes: int = 1 << 20


DEFAULT_LIMITS = ZipLimits()


def _mib(n: int) -> str:
    return f"{n / (1 << 20):.1f} MiB"


def read_members(path: str | Path, required: tuple[str, ...], optional: tuple[str, ...] = (), *,
                 limits: ZipLimits = DEFAULT_LIMITS, what: str = "model") -> dict[str, bytes]:
    """The bytes of the ``required`` (UserError if absent) and present ``optional`` members of the zip
    ``path``, read under ``limits``. UserError (one line) for anything over a cap or malformed."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{what} file {str(path)!r} not found; pass the path of the submitted file")
    size = os.path.getsize(path)
    if size > limits.max_file_bytes:
        raise UserError(f"{what} file {str(path)!r} is {_mib(size)}, over the {_mib(limits.max_file_bytes)} cap "
                        "for untrusted files; submit a smaller model")
    where = f"{what} file {str(path)!r}"

    def pick(archive: zipfile.ZipFile, infos: list[zipfile.ZipInfo]) -> dict[str, bytes]:
        by_name = {info.filename: info for info in infos}
        missing = [name for name in required if name not in by_name]
        if missing:
            raise UserError(f"{where} has no {', '.join(repr(m) for m in missing)} member; "
                            "save SB3 models with model.save(path) (stats with convert-stats)")
        return {name: _read_capped(archive, by_name[name], limits, where)
                for name in (*required, *optional) if name in by_name}

    with open(path, "rb") as fh:
        return _with_archive(fh, limits, where, pick)


def read_records(raw: bytes, *, where: str, limits: ZipLimits = DEFAULT_LIMITS) -> list[tuple[str, bytes]]:
    """Every record of the zip held in ``raw`` (e.g. the archive torch.save writes), in order, each inflated
    under ``limits``: the same caps as :func:`read_members`, for a zip inside a zip. ``where`` names it in
    errors. UserError (one line) for anything over a cap or malformed."""
    if len(raw) > limits.max_file_bytes:
        raise UserError(f"{where} is {_mib(len(raw))}, over the {_mib(limits.max_file_bytes)} cap; submit the "
                        "file model.save wrote")
    return _with_archive(io.BytesIO(raw), limits, where,
                         lambda archive, infos: [(info.filename, _read_capped(archive, info, limits, where))
                                                 for info in infos])


def stored_copy(raw: bytes, *, where: str, limits: ZipLimits = DEFAULT_LIMITS) -> io.BytesIO:
    """The zip held in ``raw``, read with :func:`read_records` and written again into a fresh zip of stored
    records: a reader that has no caps of its own (torch's, for policy.pth) then reads only what we wrote,
    never the submitted archive's headers. torch.save never compresses, so its records come out the same."""
    records = read_records(raw, where=where, limits=limits)
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", compression=zipfile.ZIP_STORED) as archive:
        while records:
            name, data = records.pop(0)  # each record's bytes are dropped once copied
            archive.writestr(zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0)), data)
    out.seek(0)
    return out


def _with_archive(fh: BinaryIO, limits: ZipLimits, where: str, read):
    """``read(archive, infos)`` over the zip ``fh`` once its directory passed the caps; every zip error -> one
    line."""
    try:
        _check_directory_size(fh, limits, where)
        with zipfile.ZipFile(fh) as archive:
            infos = archive.infolist()
            _check_directory(infos, limits, where)
            return read(archive, infos)
    except zipfile.BadZipFile as exc:
        first = str(exc).splitlines()[0] if str(exc) else "bad zip"
        raise UserError(f"{where} is not a valid zip (truncated or corrupt: {short(first, 100)}); re-save and "
                        "resubmit it") from None
    except (EOFError, OSError, NotImplementedError, RuntimeError, zlib.error) as exc:  # truncated, bad stream
        raise UserError(f"{where} cannot be read as a zip ({type(exc).__name__}); re-save and resubmit it") from None


def _check_directory_size(fh: BinaryIO, limits: ZipLimits, where: str) -> None:
    """The central directory's declared size, from the end record zipfile itself reads (``_EndRecData``, the
    function ``ZipFile`` calls; zipfile parses entries until that many bytes are used, whatever count the
    record declares)."""
    end = zipfile._EndRecData(fh)  # noqa: SLF001 (the very record ZipFile will use)
    if end is None:
        raise zipfile.BadZipFile("no end of central directory record")
    size = end[zipfile._ECD_SIZE]  # noqa: SLF001
    if size > limits.max_directory_bytes:
        raise UserError(f"{where} declares a central directory of {_mib(size)}, over the "
                        f"{_mib(limits.max_directory_bytes)} cap (a directory bomb?); submit the file model.save wrote")
    fh.seek(0)


def _check_directory(infos: list[zipfile.ZipInfo], limits: ZipLimits, where: str) -> None:
    if len(infos) > limits.max_members:
        raise UserError(f"{where} has {len(infos)} members, over the cap of {limits.max_members}; "
                        "submit the file model.save wrote")
    names = [info.filename for info in infos]
    if len(set(names)) != len(names):
        seen: set[str] = set()
        dup = next(n for n in names if n in seen or seen.add(n))
        raise UserError(f"{where} has the member {short(dup)} twice; submit the file model.save wrote")
    total = 0
    for info in infos:
        if info.flag_bits & 0x1:
            raise UserError(f"{where} has an encrypted member {short(info.filename)}; submit an unencrypted zip")
        if info.file_size > limits.max_member_bytes:
            raise UserError(f"{where}: member {short(info.filename)} inflates to {_mib(info.file_size)}, over the "
                            f"{_mib(limits.max_member_bytes)} cap (zip bomb?); submit the file model.save wrote")
        if info.file_size > limits.ratio_floor and info.file_size > limits.max_ratio * max(info.compress_size, 1):
            ratio = info.file_size / max(info.compress_size, 1)
            raise UserError(f"{where}: member {short(info.filename)} has compression ratio {ratio:.0f}, over the "
                            f"cap of {limits.max_ratio:.0f} (zip bomb?); submit the file model.save wrote")
        total += info.file_size
    if total > limits.max_total_bytes:
        raise UserError(f"{where} inflates to {_mib(total)} in all, over the {_mib(limits.max_total_bytes)} cap "
                        "(zip bomb?); submit the file model.save wrote")


def _read_capped(archive: zipfile.ZipFile, info: zipfile.ZipInfo, limits: ZipLimits, where: str) -> bytes:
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
                raise UserError(f"{where}: member {short(info.filename)} inflates past its declared "
                                f"{info.file_size} bytes (forged header, zip bomb?); submit the file model.save wrote")
            parts.append(chunk)
    return b"".join(parts)


def plain_json(raw: bytes, path: str | Path, member: str = "data") -> dict:
    """``raw`` parsed as plain JSON (an object); UserError (one line) otherwise. Values SB3 serialised with
    cloudpickle stay what they are in the file: dicts whose ``":serialized:"`` string nobody decodes."""
    try:
        data = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError, ValueError) as exc:
        raise UserError(f"{str(path)!r}: member {member!r} is not plain JSON ({type(exc).__name__}); "
                        "save SB3 models with model.save(path)") from None
    if not isinstance(data, dict):
        raise UserError(f"{str(path)!r}: member {member!r} is JSON but not an object; "
                        "save SB3 models with model.save(path)")
    return data
