"""The shipped zoo of pretrained agents: ``robust_rl/agents/zoo/<name>/`` holds ``model.zip``,
``vecnormalize.pkl`` (if the agent normalises observations) and ``card.json`` (recipe, seed, timesteps,
wall time, nominal return over 100 fixed-seed episodes, sha256). Load one with ``load_agent("zoo:<name>")``,
which first checks every file against its card's sha256 (``checked_zoo_model_path``) and refuses a mismatch."""

from __future__ import annotations

import json
from pathlib import Path

from robust_rl.errors import UserError
from robust_rl.io import sha256_file

ZOO_DIR = Path(__file__).resolve().parent


def zoo_names() -> list[str]:
    return sorted(p.name for p in ZOO_DIR.iterdir() if (p / "model.zip").is_file())


def zoo_model_path(name: str) -> Path:
    path = ZOO_DIR / name / "model.zip"
    if not path.is_file():
        import difflib

        names = zoo_names()
        close = difflib.get_close_matches(name, names, n=1)
        hint = f"did you mean zoo:{close[0]}?" if close else f"available: {', '.join(names) or 'none yet'}"
        raise UserError(f"no zoo agent named {name!r}; {hint}")
    return path


def zoo_card(name: str) -> dict:
    card = zoo_model_path(name).parent / "card.json"
    return json.loads(card.read_text()) if card.is_file() else {"name": name}


def list_zoo() -> list[dict]:
    return [zoo_card(name) for name in zoo_names()]


def checked_zoo_model_path(name: str) -> Path:
    """``zoo_model_path(name)`` after checking each file of the entry against its card's sha256: a file that
    changed, a file the card lists that is missing, or a file the loader would use that the card does not
    list raises ValueError (one line)."""
    model = zoo_model_path(name)
    folder = model.parent
    card = zoo_card(name)
    digests = card.get("sha256") or {}
    if "model.zip" not in digests:
        raise UserError(f"zoo:{name}'s card has no sha256 for model.zip, so its files cannot be checked; "
                         f"re-add it with robust-rl zoo add RUN --name {name}")
    unlisted = sorted(p.name for p in folder.iterdir() if p.is_file() and p.name != "card.json"
                      and p.name not in digests)
    if unlisted:
        raise UserError(f"zoo:{name} holds {', '.join(unlisted)}, which its card does not list; remove it or "
                         f"re-add the agent with robust-rl zoo add RUN --name {name}")
    for fname, digest in digests.items():
        path = folder / fname
        if not path.is_file():
            raise UserError(f"zoo:{name} is missing {fname}, which its card lists; restore the file")
        got = sha256_file(path)
        if got != digest:
            raise UserError(f"zoo:{name}/{fname} does not match its card (sha256 {got[:12]}…, card "
                             f"{str(digest)[:12]}…); restore the file or re-add the agent with robust-rl zoo add")
    return model
