"""robust_rl.io: whole-or-nothing files and folders, and sha256 of a file (known answers)."""

from __future__ import annotations

import pytest

from robust_rl.io import atomic_dir, atomic_path, atomic_write, sha256_file


def _hidden(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def test_sha256_file_known_answer(tmp_path):
    path = tmp_path / "abc.txt"
    path.write_bytes(b"abc")
    assert sha256_file(path) == "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"


def test_sha256_file_reads_past_one_chunk(tmp_path):
    path = tmp_path / "big.bin"
    path.write_bytes(b"a" * 1_000_000 + b"b" * 1_000_000 + b"c")  # three 1 MiB reads
    import hashlib

    assert sha256_file(path) == hashlib.sha256(path.read_bytes()).hexdigest()


def test_atomic_write_replaces_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "sub" / "out.json"
    atomic_write(path, "old", mkdir=True)
    atomic_write(path, b"new")
    assert path.read_bytes() == b"new"
    assert _hidden(path.parent) == []


def test_atomic_path_keeps_the_old_file_when_the_block_raises(tmp_path):
    path = tmp_path / "out.npz"
    path.write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_path(path) as tmp:
            assert tmp.suffix == ".npz" and tmp.parent == tmp_path
            tmp.write_text("half")
            raise RuntimeError("killed mid-write")
    assert path.read_text() == "old"
    assert _hidden(tmp_path) == []


def test_atomic_dir_replaces_the_whole_folder(tmp_path):
    final = tmp_path / "step-0000000010"
    final.mkdir()
    (final / "stale.txt").write_text("from the previous save")
    with atomic_dir(final) as tmp:
        assert tmp.is_dir() and list(tmp.iterdir()) == [] and tmp.parent == tmp_path
        assert tmp.name.startswith(".")  # a reader globbing step-* never sees it
        (tmp / "model.zip").write_bytes(b"weights")
        assert not (final / "model.zip").exists()  # nothing shows before the block ends
    assert sorted(p.name for p in final.iterdir()) == ["model.zip"]
    assert _hidden(tmp_path) == []


def test_atomic_dir_keeps_the_old_folder_when_the_block_raises(tmp_path):
    final = tmp_path / "agent"
    final.mkdir()
    (final / "card.json").write_text("old card")
    with pytest.raises(RuntimeError):
        with atomic_dir(final) as tmp:
            (tmp / "card.json").write_text("half a card")
            raise RuntimeError("killed mid-copy")
    assert (final / "card.json").read_text() == "old card"
    assert _hidden(tmp_path) == []


def test_atomic_dir_creates_the_parent_when_asked(tmp_path):
    final = tmp_path / "zoo" / "ppo-x"
    with atomic_dir(final, mkdir=True) as tmp:
        (tmp / "card.json").write_text("{}")
    assert (final / "card.json").read_text() == "{}"
