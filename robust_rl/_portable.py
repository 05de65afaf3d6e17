"""Paths and command lines as they are recorded in committed files: never machine-specific.

An absolute path inside the current folder (the repo root, where the README's commands run) becomes
relative to it; any other absolute path becomes its own name (a sweep's or run's folder name). Relative
paths stay as typed. Dependency-free, so every floor may use it.
"""

from __future__ import annotations

import os
import shlex
from pathlib import Path


def portable_path(path: str | os.PathLike, root: str | os.PathLike | None = None) -> str:
    p = Path(path)
    if not p.is_absolute():
        return str(p)
    base = Path(root) if root is not None else Path.cwd()
    try:
        rel = p.resolve().relative_to(base.resolve())
        return str(rel) if str(rel) != "." else "."
    except (ValueError, OSError):
        return p.name or "."


def portable_command(command: str | list[str], root: str | os.PathLike | None = None) -> str:
    """A shell command line with every absolute path argument (also ``--flag=/abs``) made portable."""
    tokens = shlex.split(command) if isinstance(command, str) else list(command)
    out = []
    for tok in tokens:
        flag, eq, value = tok.partition("=")
        if eq and flag.startswith("-") and value.startswith("/"):
            out.append(f"{flag}={portable_path(value, root)}")
        elif tok.startswith("/"):
            out.append(portable_path(tok, root))
        else:
            out.append(tok)
    return shlex.join(out)
