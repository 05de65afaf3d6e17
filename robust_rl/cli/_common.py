"""Shared pieces of the ``robust-rl`` subcommands: argument types, the one-line-error parser, the console."""

from __future__ import annotations

import argparse

EXIT_BAD_INPUT = 2


class UsageError(ValueError):
    """Bad command-line input; printed as one line, exit code 2."""


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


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
