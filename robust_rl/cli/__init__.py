"""``robust-rl`` command line: thin, one module per subcommand; each subcommand is one library call.

Exit codes: 0 success; 2 bad input (a ``robust_rl.errors.UserError`` or a missing/unreadable path: one line on
stderr naming the value and the fix, no traceback); 130 interrupted (finished work is saved; rerun to resume).
Any other exception is a bug: it propagates with its traceback (exit 1).

A subcommand module has ``add_parser(subparsers)``, which registers its parser and sets ``func`` (a
function of the parsed args returning the exit code). Add a module to ``SUBCOMMANDS`` to register it.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Sequence

from robust_rl.cli._common import EXIT_BAD_INPUT, Parser, UsageError
from robust_rl.errors import UserError

#: Errors of user paths (``open`` of a file the user named): bad input, like a ``UserError``.
PATH_ERRORS = (FileNotFoundError, IsADirectoryError, NotADirectoryError, PermissionError)
BUG_HINT = ("robust-rl: this is a bug, not a problem with your input; please report it with the command and "
            "the traceback above")

SUBCOMMANDS = ("attack", "sweep", "report", "train", "zoo", "adversary", "leaderboard")

__all__ = ["EXIT_BAD_INPUT", "SUBCOMMANDS", "UsageError", "build_parser", "main"]


def build_parser() -> Parser:
    import robust_rl

    p = Parser(prog="robust-rl", description=__doc__.splitlines()[0])
    p.add_argument("--version", action="version", version=f"robust-rl {robust_rl.__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=Parser)
    for name in SUBCOMMANDS:
        importlib.import_module(f"robust_rl.cli.{name}").add_parser(sub)
    return p


def _sigterm_as_interrupt():
    """SIGTERM (kill, a scheduler's preemption) unwinds like Ctrl-C: worker pools are stopped and the
    "rerun to resume" message is printed; work already saved stays saved. Returns the previous handler."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return None

    def handler(signum, frame):
        raise KeyboardInterrupt

    try:
        return signal.signal(signal.SIGTERM, handler)
    except (ValueError, OSError):  # pragma: no cover - not the main interpreter
        return None


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def _add_hint(exc: BaseException) -> None:
    """End the traceback of a bug with a one-line hint (stderr before it on Pythons without notes)."""
    if hasattr(exc, "add_note"):
        exc.add_note(BUG_HINT)
    else:  # pragma: no cover - Python 3.10
        print(BUG_HINT, file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    """Run one subcommand; returns its exit code. Bad input (a ``UserError``; a missing, unreadable or
    directory path) prints one line and returns 2. Any other exception is a bug and propagates with its
    traceback (exit 1 from the console script)."""
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # argparse: --help (0) or a usage error (2, one line already printed)
        return int(exc.code or 0)
    previous = _sigterm_as_interrupt()
    try:
        code = int(args.func(args))
        sys.stdout.flush()  # inside the try: a closed pipe shows up here, not at interpreter exit
        return code
    except (UserError, *PATH_ERRORS) as exc:  # bad input: one line, no traceback
        print(f"robust-rl: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:  # `robust-rl zoo list | head`: the reader went away; nothing more to say
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except KeyboardInterrupt:
        print("robust-rl: interrupted (finished work is saved; rerun the same command to resume)",
              file=sys.stderr)
        return 130
    except Exception as exc:  # anything else (a plain ValueError included) is a bug: keep its traceback
        _add_hint(exc)
        raise
    finally:
        if previous is not None:
            import signal

            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
