"""The shipped zoo of pretrained agents: ``robust_rl/agents/zoo/<name>/`` holds ``model.zip``,
``vecnormalize.pkl`` (if the agent normalises observations) and ``card.json`` (recipe, seed, timesteps,
wall time, nominal return over 100 fixed-seed episodes, sha256). Load one with ``load_agent("zoo:<name>")``."""

from __future__ import annotations

import json
from pathlib import Path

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
        raise ValueError(f"no zoo agent named {name!r}; {hint}")
    return path


def zoo_card(name: str) -> dict:
    card = zoo_model_path(name).parent / "card.json"
    return json.loads(card.read_text()) if card.is_file() else {"name": name}


def list_zoo() -> list[dict]:
    return [zoo_card(name) for name in zoo_names()]
