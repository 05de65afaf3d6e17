"""The shipped specs, found by name or by path: threat models (``attacks/``), recipes (``train/``), grids (``eval/``).

The editable copies are the checkout's top-level ``attacks/``, ``train/`` and ``eval/`` folders. This package
holds a link to each (``robust_rl/specs/attacks -> ../../attacks``), so a wheel carries the YAML files inside
the package and an installed ``robust_rl`` finds them from any working directory. Every lookup of a spec
folder goes through :func:`spec_folder`; every lookup of one spec through :func:`find_spec`.

Resolution of ``find_spec(kind, text)``:

1. an existing file is read as is;
2. a bare name (no ``/``; ``.yaml`` optional) is ``./<kind>/<name>.yaml`` when the working directory has one
   (a checkout's editable copy), else the shipped ``<kind>/<name>.yaml``;
3. ``<kind>/<file>`` that does not exist relative to the working directory is the shipped file of that name.

Anything else comes back unchanged, so the caller's own "not found" message names what was given.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["KINDS", "find_spec", "shipped_names", "spec_folder"]

#: The spec folders and what each holds.
KINDS = {"attacks": "threat model", "train": "training recipe", "eval": "benchmark grid"}
_SUFFIXES = (".yaml", ".yml")


def _check_kind(kind: str) -> str:
    if kind not in KINDS:
        raise ValueError(f"unknown spec folder {kind!r}; use one of {', '.join(KINDS)}")
    return kind


def spec_folder(kind: str) -> Path:
    """The shipped folder of ``kind`` (``attacks``, ``train`` or ``eval``), resolved to a real directory.

    In an installed wheel it lies inside this package; in a checkout the package's link resolves to the
    top-level folder, and where links were not checked out (a plain copy) the top-level folder is used."""
    _check_kind(kind)
    here = Path(__file__).resolve().parent
    inside = (here / kind).resolve()
    if inside.is_dir():
        return inside
    checkout = here.parents[1] / kind
    return checkout.resolve() if checkout.is_dir() else inside


def shipped_names(kind: str) -> list[str]:
    """The names (file stems) of the shipped specs of ``kind``, sorted."""
    folder = spec_folder(kind)
    return sorted({p.stem for p in folder.iterdir() if p.suffix in _SUFFIXES}) if folder.is_dir() else []


def find_spec(kind: str, path_or_name: str | Path) -> Path:
    """The file a spec argument names (see the module docstring); unchanged when nothing matches."""
    _check_kind(kind)
    text = str(path_or_name)
    path = Path(text)
    if path.is_file():
        return path
    if "/" not in text and "\\" not in text and text not in ("", ".", ".."):
        stem = text[: -len(path.suffix)] if path.suffix in _SUFFIXES else text
        for folder in (Path.cwd() / kind, spec_folder(kind)):
            for suffix in _SUFFIXES:
                candidate = folder / f"{stem}{suffix}"
                if candidate.is_file():
                    return candidate
        return path
    if path.parent == Path(kind):
        shipped = spec_folder(kind) / path.name
        if shipped.is_file():
            return shipped
    return path
