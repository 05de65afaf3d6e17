"""The one error type for bad input: ``UserError`` (the CLI prints it as one line and exits 2)."""

from __future__ import annotations

__all__ = ["UserError", "short"]


class UserError(ValueError):
    """Bad input from the user or a submitted file: the message names the value and the fix.

    A ``ValueError`` subclass, so callers that catch ``ValueError`` keep working. Anything that is not a
    ``UserError`` (or one of the other documented input errors) is a bug and keeps its traceback."""


def short(value: object, limit: int = 80) -> str:
    """``repr(value)`` cut to ``limit`` characters, for quoting untrusted values in one-line errors."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."
