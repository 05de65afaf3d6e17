"""Shared pieces of the ``robust-rl`` subcommands: argument types, the one-line-error parser, the console."""

from __future__ import annotations

import argparse

from robust_rl.errors import UserError, short

EXIT_BAD_INPUT = 2


class UsageError(UserError):
    """Bad command-line input; printed as one line, exit code 2."""


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {short(text)}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def _capped_int(text: str, cap: int, what: str) -> int:
    value = positive_int(text)
    if value > cap:
        raise argparse.ArgumentTypeError(f"{value} {what} is over the cap of {cap:,}; ask for fewer")
    return value


def episodes_int(text: str) -> int:
    """--episodes: a positive integer up to ``robust_rl.eval.grid.MAX_EPISODES``."""
    from robust_rl.eval.grid import MAX_EPISODES

    return _capped_int(text, MAX_EPISODES, "episodes")


def horizon_int(text: str) -> int:
    """--horizon: a positive integer up to ``robust_rl.eval.grid.MAX_HORIZON`` steps."""
    from robust_rl.eval.grid import MAX_HORIZON

    return _capped_int(text, MAX_HORIZON, "steps of window")


def number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None


class Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2 (argparse's own convention too)
        self.exit(EXIT_BAD_INPUT, f"robust-rl: error: {message} (see `{self.prog} --help`)\n")


def console():
    from rich.console import Console

    return Console(stderr=False)


def progress_bar(enabled: bool, total: int | None, desc: str, unit: str = "it"):
    """A progress bar on stderr (tqdm, like the evaluation's per-episode bar), or None when ``enabled`` is false
    (``--no-progress``)."""
    if not enabled:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit=unit, leave=False, mininterval=0.5)


def env_kwargs_arg(items) -> dict:
    """``--env-kwargs KEY=VALUE ...`` (rl-zoo's ``KEY:VALUE`` too) -> dict; values are Python literals
    (``True``, ``0.5``, ``[1, 2]``) or else strings."""
    import ast

    out: dict = {}
    for item in items or ():
        sep = "=" if "=" in item else ":"
        key, found, text = item.partition(sep)
        key = key.strip()
        if not found or not key.isidentifier():
            raise UserError(f"--env-kwargs {short(item)}: write KEY=VALUE, e.g. --env-kwargs continuous=True "
                            "gravity=-9.8")
        try:
            out[key] = ast.literal_eval(text.strip())
        except (ValueError, SyntaxError, TypeError, MemoryError, RecursionError):
            out[key] = text.strip()
    return out
